"""Both scoring protocols on a tiny job with a hand-computed answer, and the per-pose file beside metrics.json.

A self-model that predicts nothing (its density output pinned far below zero) scores, per test pose, the share
of the mask it is scored against. Against the clean truth that is the pose's robot share r; against the masks
FFKSM's colour threshold makes of the salt-and-pepper test images on the white wall it is what the noise leaves:
a robot pixel stays robot unless salted (1 - p/2), a wall pixel turns robot when peppered (p/2), so
r (1 - p/2) + (1 - r) p/2 in expectation.
"""

import json

import numpy as np
import pytest
import torch

from selfmodel.base.builders import build_datamodule
from selfmodel.ffksm.build import build_ffksm
from selfmodel.ffksm.evaluate import evaluate_ffksm
from selfmodel.ffksm.per_pose import read_examples, read_per_pose
from tests.helpers import TINY, compose_config

P = 0.5


def blank_model(tmp_path, overrides):
    cfg = compose_config(tmp_path / "run", tmp_path / "cache",
                         [*TINY, "data.n_test=24", "model.evaluation.n_3d_poses=0", *overrides])
    dm = build_datamodule(cfg)
    dm.setup()
    module = build_ffksm(cfg, dm)
    with torch.no_grad():
        last = module.field.head[-1]
        last.weight.zero_()
        last.bias[0] = -40.0  # density softplus(-40) ~ 4e-18: alpha 0 on every ray
    return cfg, dm, module


def test_both_protocols_on_a_model_that_predicts_nothing(tmp_path):
    cfg, dm, module = blank_model(tmp_path, ["noise=sp", f"noise.p={P}", "pipeline=ffksm"])
    out = tmp_path / "run"
    metrics = evaluate_ffksm(module, dm, out, cfg)
    _, gt, _ = dm.split_truth("test", mask="body")
    r = gt.flatten(1).mean(dim=1).double().numpy()  # each test pose's robot share

    per_pose = read_per_pose(out)
    assert per_pose["pose"].tolist() == list(range(24))
    assert per_pose["mask_mse"] == pytest.approx(r, abs=1e-9)  # protocol 1: the clean truth
    assert metrics["test/mask_mse"] == pytest.approx(r.mean(), abs=1e-9)

    expected = r * (1 - P / 2) + (1 - r) * P / 2  # protocol 2: the colour threshold's masks of the noisy images
    pixels = gt[0].numel() * len(r)
    sd = np.sqrt(P / 2 * (1 - P / 2) / pixels)  # binomial spread of the flipped share over all test pixels
    assert metrics["test/mask_mse_vs_pipeline"] == pytest.approx(expected.mean(), abs=4 * sd)
    assert per_pose["mask_mse_vs_pipeline"].mean() == pytest.approx(metrics["test/mask_mse_vs_pipeline"])
    assert metrics["test/test_mask_iou"] < 0.5  # half the pixels flipped: the noisy masks are far from the truth
    for key in ("nn_mask_mse", "random_mask_mse", "nn_mask_mse_vs_pipeline", "random_mask_mse_vs_pipeline"):
        assert per_pose[key].mean() == pytest.approx(metrics[f"test/{key}"]), key
    assert "chamfer_l2" not in per_pose  # no pose scored in 3-D

    examples = read_examples(out)
    n = int(cfg.model.evaluation.n_picture_poses)
    assert examples["image"].shape == (n, 32, 32, 3) and examples["image"].dtype == np.uint8
    assert np.array_equal(examples["truth"], gt[:n, 0].bool().numpy())
    flipped = examples["pipeline_mask"] != examples["truth"]
    assert 0.2 < flipped.mean() < 0.3  # a pixel flips when peppered on the wall or salted on the arm: p/2
    assert np.isin(examples["image"], [0, 255]).mean() > 0.45  # the corrupted image, not the clean one
    json.dumps(metrics)  # plain numbers


def test_the_protocols_agree_where_the_pipeline_masks_are_the_truth(tmp_path):
    cfg, dm, module = blank_model(tmp_path, ["pipeline=ffksm"])  # clean white wall: colour mask == truth
    metrics = evaluate_ffksm(module, dm, tmp_path / "run", cfg)
    assert metrics["test/test_mask_iou"] == 1.0
    assert metrics["test/mask_mse_vs_pipeline"] == pytest.approx(metrics["test/mask_mse"], abs=1e-12)
    assert metrics["test/nn_mask_mse_vs_pipeline"] == pytest.approx(metrics["test/nn_mask_mse"], abs=1e-12)

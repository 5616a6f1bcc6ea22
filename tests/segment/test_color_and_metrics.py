"""The colour-threshold baseline on white backgrounds, and the mask metrics on hand-computed pairs."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from selfmodel.background.composited import ProceduralBackground, composite
from selfmodel.metrics.mask import mask_f1, mask_iou
from selfmodel.segment.color import ColorThresholdSegmenter
from tests.segment.synthetic import synthetic_arm


def test_color_threshold_is_exact_on_white_synthetic():
    image, robot, _ = synthetic_arm(4)
    assert torch.equal(ColorThresholdSegmenter()(image), robot)


def test_color_threshold_is_exact_on_white_simulated_arm():
    arm = pytest.importorskip("sim.arm")
    sim = arm.ArmSimulator(resolution=64)
    qs = sim.sample_valid_poses(3, rng=0)
    for q in qs:
        r = sim.render(q)
        image = torch.from_numpy(np.ascontiguousarray(r.rgb)).permute(2, 0, 1)[None].float() / 255
        gt = torch.from_numpy(r.robot_mask)[None, None].float()
        assert gt.sum() > 0
        assert torch.equal(ColorThresholdSegmenter()(image), gt)


def test_color_threshold_fails_in_dark_clutter():
    g = torch.Generator().manual_seed(0)
    bg = torch.stack([ProceduralBackground("dark").sample(g, 32, 32) for _ in range(4)])
    image, robot, geom = synthetic_arm(4)
    cluttered = composite(image, geom, bg)
    assert float(mask_iou(ColorThresholdSegmenter()(cluttered), robot)) < 0.7


def test_iou_and_f1_match_hand_computed_values():
    pred = torch.tensor([[1, 1, 0], [0, 1, 0], [0, 0, 0]], dtype=torch.float32).view(1, 1, 3, 3)
    target = torch.tensor([[1, 0, 0], [0, 1, 1], [0, 0, 0]], dtype=torch.float32).view(1, 1, 3, 3)
    # TP = 2, FP = 1, FN = 1: IoU = 2 / 4, F1 = 2 TP / (2 TP + FP + FN) = 4 / 6
    assert float(mask_iou(pred, target)) == pytest.approx(0.5)
    assert float(mask_f1(pred, target)) == pytest.approx(2 / 3)

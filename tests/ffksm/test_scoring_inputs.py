"""Scoring reads what it needs without making images: the test split's truth from the renders, and the
nearest-neighbour baseline's training masks from the self-model's memo when it holds them all."""

import torch

from selfmodel.base.builders import build_datamodule
from selfmodel.data import dataset as dataset_module
from selfmodel.ffksm.build import build_ffksm
from selfmodel.ffksm.evaluate import pipeline_masks, training_masks
from tests.helpers import TINY, compose_config


def _built(tmp_path, overrides=()):
    cfg = compose_config(tmp_path, tmp_path / "cache", [*TINY, *overrides])
    dm = build_datamodule(cfg)
    dm.setup()
    return dm, build_ffksm(cfg, dm)


def test_split_truth_equals_the_loaders_batches(tmp_path):
    dm, _ = _built(tmp_path, ["noise=gauss", "background=clutter"])
    q, mask, ee = dm.split_truth("test")
    batches = list(dm.test_dataloader())
    assert torch.equal(q, torch.cat([b["q"] for b in batches]))
    assert torch.equal(mask, torch.cat([b["mask"] for b in batches]))
    assert torch.equal(ee, torch.cat([b["ee"] for b in batches]))


def test_training_masks_come_from_a_full_memo_without_making_frames(tmp_path, monkeypatch):
    dm, module = _built(tmp_path, ["noise=sp", "noise.p=0.2"])
    module.eval()
    made = pipeline_masks(module, dm.loader("train", batch_size=16), training_split=True)  # fills the memo
    assert len(module.train_masks) == len(made[0])

    def no_frames(self, i, epoch):
        raise AssertionError("a training frame was made")

    monkeypatch.setattr(dataset_module.CompositedDataset, "_make", no_frames)
    kept = training_masks(module, dm)
    for a, b in zip(kept, made, strict=True):
        assert torch.equal(a, b)


def test_training_masks_without_a_memo_segment_every_frame(tmp_path):
    dm, module = _built(tmp_path, ["noise=sp", "noise.p=0.2"])
    module.eval()
    q, masks, gt = training_masks(module, dm)
    assert len(module.train_masks) == len(q) == len(masks) == len(gt)
    assert masks.dtype == torch.bool and not torch.equal(masks, gt)  # the noisy frames' colour masks

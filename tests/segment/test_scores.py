"""Per-frame confusion counts: known answers, torchmetrics' numbers to the bit, families scored in one pass."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn
from torch.utils.data import DataLoader, Subset
from torchmetrics.classification import BinaryF1Score, BinaryJaccardIndex

from selfmodel.data.labelled import LabelledDataModule, write_labelled
from selfmodel.metrics.mask import confusion_counts, iou_f1
from selfmodel.segment.evaluate import evaluate_segmenter, score_segmenter_groups, score_segmenters
from tests.segment.synthetic import synthetic_arm


def test_counts_and_scores_known_answer():
    pred = torch.zeros(2, 1, 2, 3)
    target = torch.zeros(2, 1, 2, 3)
    pred[0, 0, 0] = 1.0  # frame 0: 3 predicted, 2 of them right, 1 missed
    target[0, 0, 0, :2] = 1.0
    target[0, 0, 1, 0] = 1.0
    target[1, 0, 1, 2] = 1.0  # frame 1: nothing predicted, 1 missed
    counts = confusion_counts(pred, target)
    assert counts.tolist() == [[2, 1, 1], [0, 0, 1]]
    iou, f1 = iou_f1(counts)  # tp 2, fp 1, fn 2
    assert iou == pytest.approx(2 / 5) and f1 == pytest.approx(4 / 7)
    assert iou_f1(counts[1]) == (0.0, 0.0)  # an arm missed entirely
    assert iou_f1(torch.zeros(1, 3, dtype=torch.long)) == (1.0, 1.0)  # no arm and none found: perfect
    with pytest.raises(ValueError, match="must be"):
        confusion_counts(pred, target[:, :, :1])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_same_numbers_as_torchmetrics_to_the_bit(seed):
    g = torch.Generator().manual_seed(seed)
    pred = (torch.rand(40, 1, 30, 30, generator=g) < 0.3).float()
    target = (torch.rand(40, 1, 30, 30, generator=g) < 0.1).float()
    counts = torch.cat([confusion_counts(pred[i : i + 7], target[i : i + 7]) for i in range(0, 40, 7)])
    iou = BinaryJaccardIndex(validate_args=False, zero_division=1.0)
    f1 = BinaryF1Score(validate_args=False, zero_division=1.0)
    for i in range(0, 40, 7):
        iou.update(pred[i : i + 7].flatten(), target[i : i + 7].flatten().long())
        f1.update(pred[i : i + 7].flatten(), target[i : i + 7].flatten().long())
    assert iou_f1(counts) == (float(iou.compute()), float(f1.compute()))


class _Dark(nn.Module):
    """Dark pixels are arm; counts the frames it sees."""

    def __init__(self) -> None:
        super().__init__()
        self.frames = 0

    def forward(self, image: torch.Tensor, reference: torch.Tensor | None = None) -> torch.Tensor:
        self.frames += image.shape[0]
        return (image.mean(dim=1, keepdim=True) < 0.5).float()


class _Frames(torch.utils.data.Dataset):
    def __init__(self, image: torch.Tensor, mask: torch.Tensor) -> None:
        self.image, self.mask = image, mask

    def __len__(self) -> int:
        return len(self.image)

    def __getitem__(self, i: int) -> dict:
        return {"image": self.image[i], "mask": self.mask[i], "index": i}


def _noisy_arm(n: int = 10, size: int = 24):
    image, mask, _ = synthetic_arm(n, size=size)
    g = torch.Generator().manual_seed(3)
    return (image + 0.6 * torch.rand(image.shape, generator=g)).clamp(0, 1), mask  # some errors to count


def test_groups_scored_in_one_pass_equal_their_own_loaders():
    image, mask = _noisy_arm()
    ds = _Frames(image, mask)
    groups = {"a": [0, 3, 4, 9], "b": [1, 2, 5, 6, 7, 8]}
    seg = _Dark()
    whole, pictures, by_group = score_segmenter_groups({"dark": seg}, DataLoader(ds, batch_size=3), groups, keep=3)
    assert seg.frames == 10  # every frame once
    assert whole == score_segmenters({"dark": _Dark()}, DataLoader(ds, batch_size=4))[0]
    for name, idx in groups.items():
        want, want_pics = score_segmenters({"dark": _Dark()}, DataLoader(Subset(ds, idx), batch_size=4), keep=3)
        got, pics = by_group[name]
        assert got == want and got["dark"]["n"] == len(idx)
        assert torch.equal(pics["image"], want_pics["image"]) and torch.equal(pics["target"], want_pics["target"])
        assert torch.equal(pics["masks"]["dark"], want_pics["masks"]["dark"])
    assert torch.equal(pictures["image"], image[:3])


def test_a_labelled_folder_and_its_families_in_one_pass(tmp_path):
    image, mask = _noisy_arm(n=9)
    frames = (image.permute(0, 2, 3, 1).numpy() * 255).round().astype(np.uint8)
    fams = ["dark", "lab", "dark", "motion", "lab", "dark", "motion", "lab", "dark"]
    folder = write_labelled(tmp_path / "set", frames, mask[:, 0].numpy() > 0.5, np.zeros((9, 4), np.float32), fams)
    dm = LabelledDataModule(str(folder), resolution=24, eval_batch_size=4, progress=False)
    dm.setup()
    seg = _Dark()
    metrics = evaluate_segmenter(seg, dm, tmp_path / "out")
    assert seg.frames == 9
    for fam, loader in dm.family_loaders().items():  # each family on its own loader, as before
        want = score_segmenters({"learned": _Dark()}, loader)[0]["learned"]
        assert metrics[f"test/{fam}/iou"] == want["iou"] and metrics[f"test/{fam}/f1"] == want["f1"]
        assert (tmp_path / "out" / f"segmentation_{fam}.png").is_file()
    assert 0.0 < metrics["test/iou"] < 1.0

"""``model.evaluation.heldout_grid``: the held-out grid is scored only when asked for."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf
from torch import nn

from selfmodel.segment.evaluate import evaluate_segmenter
from tests.segment.synthetic import synthetic_arm


class _Threshold(nn.Module):
    def forward(self, image: torch.Tensor, reference: torch.Tensor | None = None) -> torch.Tensor:
        return (image.mean(dim=1, keepdim=True) < 0.3).float()


class _Data:
    """The configured test split only; any use of the grid's renders fails loudly."""

    eval_batch_size, seed = 4, 0

    def __init__(self) -> None:
        image, mask, _ = synthetic_arm(8, size=24)
        self._batches = [{"image": image[i : i + 4], "mask": mask[i : i + 4]} for i in (0, 4)]

    def test_dataloader(self) -> list[dict]:
        return self._batches

    @property
    def renders(self) -> dict:
        raise AssertionError("the held-out grid was scored")


def _cfg(heldout) -> object:
    grid = {"backgrounds": {"never": {"_target_": "no.such.Background"}}, "corruptions": {"none": None}}
    ev = {"n_poses": 2, "grid": grid}
    if heldout is not None:
        ev["heldout_grid"] = heldout
    return OmegaConf.create({"model": {"evaluation": ev}, "denoise": None})


@pytest.mark.parametrize("heldout", [None, False])
def test_grid_not_scored_unless_asked(tmp_path: Path, heldout) -> None:
    metrics = evaluate_segmenter(_Threshold(), _Data(), tmp_path, _cfg(heldout))
    assert set(metrics) == {"test/iou", "test/f1", "test/color_iou", "test/color_f1"}
    assert metrics["test/iou"] > 0.9  # dark arm on white: the threshold finds it


def test_grid_scored_when_asked(tmp_path: Path) -> None:
    with pytest.raises(AssertionError, match="held-out grid was scored"):
        evaluate_segmenter(_Threshold(), _Data(), tmp_path, _cfg(True))


def test_heldout_grid_must_be_a_boolean(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="model.evaluation.heldout_grid must be true or false"):
        evaluate_segmenter(_Threshold(), _Data(), tmp_path, _cfg("yes"))

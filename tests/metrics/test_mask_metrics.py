"""IoU and F1 from counts give torchmetrics' numbers to the bit (what scoring reported before)."""

import pytest
import torch
from torchmetrics.functional.classification import binary_f1_score, binary_jaccard_index

from selfmodel.metrics.mask import mask_f1, mask_iou


@pytest.mark.parametrize("trial", range(8))
def test_iou_and_f1_equal_torchmetrics(trial):
    g = torch.Generator().manual_seed(trial)
    pred = torch.rand(4, 1, 50, 50, generator=g) ** (1 + trial % 3)  # soft silhouettes, thresholded at 0.5
    target = (torch.rand(4, 1, 50, 50, generator=g) < 0.05 * (trial % 4)).float()
    iou = binary_jaccard_index(pred.flatten(), target.flatten().long(), threshold=0.5, zero_division=1.0)
    f1 = binary_f1_score(pred.flatten(), target.flatten().long(), threshold=0.5, zero_division=1.0)
    assert float(mask_iou(pred, target)) == float(iou)
    assert float(mask_f1(pred, target)) == float(f1)


def test_known_values_and_empty_masks():
    pred = torch.tensor([[1.0, 1.0, 0.0, 0.0]])
    target = torch.tensor([[1.0, 0.0, 1.0, 0.0]])
    assert float(mask_iou(pred, target)) == pytest.approx(1 / 3)
    assert float(mask_f1(pred, target)) == pytest.approx(0.5)
    empty = torch.zeros(2, 1, 4, 4)
    assert float(mask_iou(empty, empty)) == 1.0 and float(mask_f1(empty, empty)) == 1.0
    with pytest.raises(ValueError, match="one shape"):
        mask_iou(torch.zeros(2, 4), torch.zeros(2, 5))

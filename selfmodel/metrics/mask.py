"""Binary-mask metrics: pixel MSE, and IoU / F1 of the robot class from confusion counts.

IoU and F1 count true positives, false positives and false negatives over every pixel of the batch and divide,
as torchmetrics' ``binary_jaccard_index`` / ``binary_f1_score`` reduce them (counts in int64, then one float32
division; ``zero_division=1``), so the numbers are the same to the bit; counting directly skips torchmetrics'
confusion-matrix update, which is most of the scoring time on 2,000 frames of 100 x 100 pixels.
"""

from __future__ import annotations

import torch


def mask_mse(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Per-image mean squared error between (B, 1, H, W) masks/silhouettes in [0, 1]; returns (B,)."""
    return ((pred.float() - target.float()) ** 2).flatten(1).mean(dim=1)


def _counts(pred: torch.Tensor, target: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    if pred.shape != target.shape:
        raise ValueError(f"pred {tuple(pred.shape)} and target {tuple(target.shape)} must have one shape")
    p = pred.flatten() > 0.5
    t = target.flatten() > 0.5
    tp = torch.count_nonzero(p & t)  # count_nonzero: ~25x faster than sum() on bool
    return tp, torch.count_nonzero(p) - tp, torch.count_nonzero(t) - tp


def _ratio(num: torch.Tensor, den: torch.Tensor) -> torch.Tensor:
    return num.float() / den.float() if int(den) != 0 else torch.ones(())


def mask_iou(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """IoU of the robot class over all pixels of the batch: tp / (tp + fp + fn), 1 where both are empty.

    Args:
        pred: (B, ...) mask or silhouette in [0, 1], robot where > 0.5.
        target: (B, ...) of the same shape, robot where > 0.5.

    Example:
        >>> float(mask_iou(torch.tensor([1.0, 1.0, 0.0]), torch.tensor([1.0, 0.0, 1.0])))
        0.3333333432674408
    """
    tp, fp, fn = _counts(pred, target)
    return _ratio(tp, tp + fp + fn)


def mask_f1(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """F1 of the robot class over all pixels of the batch: 2 tp / (2 tp + fn + fp), 1 where both are empty.

    Example:
        >>> float(mask_f1(torch.tensor([1.0, 1.0, 0.0]), torch.tensor([1.0, 0.0, 1.0])))
        0.5
    """
    tp, fp, fn = _counts(pred, target)
    return _ratio(2 * tp, 2 * tp + fn + fp)

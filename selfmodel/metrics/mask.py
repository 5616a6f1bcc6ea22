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


def confusion_counts(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Per-frame true positives, false positives and false negatives of the robot class.

    Args:
        pred, target: (B, ...) masks of the same shape, robot > 0.5 (e.g. (B, 1, H, W) in {0, 1}, float or bool).

    Returns:
        (B, 3) int64: tp, fp, fn of each frame.

    Example:
        >>> pred = torch.tensor([[[[1.0, 1.0], [0.0, 0.0]]]])
        >>> target = torch.tensor([[[[1.0, 0.0], [1.0, 0.0]]]])
        >>> confusion_counts(pred, target).tolist()
        [[1, 1, 1]]
    """
    if pred.shape != target.shape or pred.ndim < 1:
        raise ValueError(f"pred {tuple(pred.shape)} and target {tuple(target.shape)} must be (B, ...) of one shape")
    p = (pred > 0.5).reshape(len(pred), -1)
    t = (target > 0.5).reshape(len(target), -1)
    tp = torch.count_nonzero(p & t, dim=1)  # count_nonzero: ~25x faster than sum() on bool
    return torch.stack([tp, torch.count_nonzero(p, dim=1) - tp, torch.count_nonzero(t, dim=1) - tp], dim=1)


def _counts(pred: torch.Tensor, target: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """tp, fp, fn over every pixel of the batch."""
    if pred.shape != target.shape:
        raise ValueError(f"pred {tuple(pred.shape)} and target {tuple(target.shape)} must have one shape")
    tp, fp, fn = confusion_counts(pred.reshape(1, -1), target.reshape(1, -1))[0]
    return tp, fp, fn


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

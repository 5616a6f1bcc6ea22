"""Binary-mask metrics: pixel MSE, and IoU / F1 of the robot class from confusion counts: the one IoU and F1
of the project (the self-model's masks, the segmenter's, the report's).

IoU and F1 count true positives, false positives and false negatives over every pixel of a set (a batch, a
folder, a family: frames' counts are summed, :func:`confusion_counts` then :func:`iou_f1`) and divide, in int64
then one float32 division, as torchmetrics' ``binary_jaccard_index`` / ``binary_f1_score`` do. **Empty masks**:
a set whose truth and prediction are both empty scores IoU 1 and F1 1 (nothing to find, nothing found;
torchmetrics' ``zero_division=1``). Counting directly skips torchmetrics' confusion-matrix update, which is
most of the scoring time on 2,000 frames of 100 x 100 pixels.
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


def iou_f1(counts: torch.Tensor) -> tuple[float, float]:
    """IoU and F1 of the frames whose confusion counts are given (summed first); 1 and 1 where the set's
    truth and prediction are both empty.

    Args:
        counts: (N, 3) or (3,) integer tp, fp, fn (from :func:`confusion_counts`).

    Returns:
        (IoU, F1) = (tp / (tp + fp + fn), 2 tp / (2 tp + fn + fp)), in float32.

    Example:
        >>> iou_f1(torch.tensor([[1, 1, 1], [2, 0, 0]]))
        (0.6000000238418579, 0.75)
        >>> iou_f1(torch.zeros(2, 3, dtype=torch.int64))
        (1.0, 1.0)
    """
    total = counts.reshape(-1, 3).sum(0) if counts.numel() else torch.zeros(3, dtype=torch.int64)
    tp, fp, fn = (total[k].float() for k in range(3))
    denom = tp + fp + fn
    if float(denom) == 0:
        return 1.0, 1.0
    return float(tp / denom), float(2.0 * tp / (2.0 * tp + fn + fp))


def _batch_counts(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """tp, fp, fn over every pixel of the batch, (3,)."""
    if pred.shape != target.shape:
        raise ValueError(f"pred {tuple(pred.shape)} and target {tuple(target.shape)} must have one shape")
    return confusion_counts(pred.reshape(1, -1), target.reshape(1, -1))[0]


def mask_iou(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """IoU of the robot class over all pixels of the batch: tp / (tp + fp + fn), 1 where both are empty.

    Args:
        pred: (B, ...) mask or silhouette in [0, 1], robot where > 0.5.
        target: (B, ...) of the same shape, robot where > 0.5.

    Example:
        >>> float(mask_iou(torch.tensor([1.0, 1.0, 0.0]), torch.tensor([1.0, 0.0, 1.0])))
        0.3333333432674408
    """
    return torch.tensor(iou_f1(_batch_counts(pred, target))[0])


def mask_f1(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """F1 of the robot class over all pixels of the batch: 2 tp / (2 tp + fn + fp), 1 where both are empty.

    Example:
        >>> float(mask_f1(torch.tensor([1.0, 1.0, 0.0]), torch.tensor([1.0, 0.0, 1.0])))
        0.5
    """
    return torch.tensor(iou_f1(_batch_counts(pred, target))[1])

"""IoU and F1 of binary robot masks from per-frame confusion counts, with torchmetrics' arithmetic.

Scoring keeps three integers per frame (true positives, false positives, false negatives of the robot class;
:func:`selfmodel.metrics.mask.confusion_counts`, re-exported here)
instead of a metric object per segmenter and per condition: a set's IoU and F1 are its frames' counts summed,
so one pass over a labelled folder scores the whole folder and every family in it (before, each family's frames
went through the network a second time). :func:`iou_f1` does torchmetrics' ``BinaryJaccardIndex`` /
``BinaryF1Score`` reduction (float32, the same order of operations, 0 where a denominator is 0), so the numbers
are the same to the last bit.
"""

from __future__ import annotations

import torch

from selfmodel.metrics.mask import confusion_counts


def iou_f1(counts: torch.Tensor) -> tuple[float, float]:
    """IoU and F1 of the frames whose counts are given (summed first), as torchmetrics computes them.

    Args:
        counts: (N, 3) or (3,) integer tp, fp, fn (from :func:`confusion_counts`).

    Returns:
        (IoU, F1) = (tp / (fp + fn + tp), 2 tp / (2 tp + fn + fp)), in float32; 0 where the denominator is 0.

    Example:
        >>> iou_f1(torch.tensor([[1, 1, 1], [2, 0, 0]]))
        (0.6000000238418579, 0.75)
    """
    total = counts.reshape(-1, 3).sum(0) if counts.numel() else torch.zeros(3, dtype=torch.int64)
    tp, fp, fn = (total[k].float() for k in range(3))
    denom = fp + fn + tp
    iou = tp / denom if float(denom) != 0 else torch.zeros(())
    f1_denom = 2.0 * tp + 1.0 * fn + fp
    f1 = 2.0 * tp / f1_denom if float(f1_denom) != 0 else torch.zeros(())
    return float(iou), float(f1)


__all__ = ["confusion_counts", "iou_f1"]

"""Binary-mask metrics: pixel MSE, IoU and F1 (IoU/F1 via torchmetrics)."""

from __future__ import annotations

import torch
from torchmetrics.functional.classification import binary_f1_score, binary_jaccard_index


def mask_mse(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Per-image mean squared error between (B, 1, H, W) masks/silhouettes in [0, 1]; returns (B,)."""
    return ((pred.float() - target.float()) ** 2).flatten(1).mean(dim=1)


def mask_iou(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """IoU of the robot class over all pixels of the batch (pred thresholded at 0.5)."""
    # validate_args=False: the argument check runs torch.unique over every pixel, ~10x the metric itself.
    return binary_jaccard_index(
        pred.flatten().float(), target.flatten().long(), threshold=0.5, zero_division=1.0, validate_args=False
    )


def mask_f1(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """F1 of the robot class over all pixels of the batch (pred thresholded at 0.5)."""
    return binary_f1_score(
        pred.flatten().float(), target.flatten().long(), threshold=0.5, zero_division=1.0, validate_args=False
    )

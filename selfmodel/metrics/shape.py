"""3-D morphology metrics: Chamfer-L2 and point MSE between point sets, volumetric IoU, end-effector error."""

from __future__ import annotations

import numpy as np
import torch


def nearest_sq_dist(a: torch.Tensor, b: torch.Tensor, chunk: int = 4096) -> torch.Tensor:
    """For each point of a (N, 3), the squared distance to its nearest point in b (M, 3); returns (N,)."""
    out = []
    for s in range(0, len(a), chunk):
        out.append(torch.cdist(a[s : s + chunk], b).min(dim=1).values ** 2)
    return torch.cat(out) if out else a.new_zeros(0)


def chamfer_l2(pred: torch.Tensor, gt: torch.Tensor) -> tuple[float, float]:
    """Symmetric Chamfer-L2 (m^2): mean nearest squared distance pred->gt plus gt->pred.

    Returns:
        (chamfer, point_mse) where point_mse is the pred->gt half (the paper's 3-D MSE). An empty prediction
        scores as if every predicted point were at the workspace origin.
    """
    if len(pred) == 0:
        pred = gt.new_zeros(1, 3)
    to_gt = nearest_sq_dist(pred, gt).mean()
    to_pred = nearest_sq_dist(gt, pred).mean()
    return float(to_gt + to_pred), float(to_gt)


def voxel_iou(pred: torch.Tensor, gt: torch.Tensor) -> float:
    """IoU of two boolean occupancy grids of the same shape."""
    inter = (pred & gt).sum().item()
    union = (pred | gt).sum().item()
    return 1.0 if union == 0 else inter / union


def voxel_grid(radius: float, resolution: int) -> torch.Tensor:
    """Centres of a resolution^3 grid filling the cube [-radius, radius]^3; returns (resolution^3, 3)."""
    c = (torch.arange(resolution, dtype=torch.float32) + 0.5) / resolution * 2 * radius - radius
    x, y, z = torch.meshgrid(c, c, c, indexing="ij")
    return torch.stack([x, y, z], -1).reshape(-1, 3)


def links_occupancy(simulator, q: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Ground-truth occupancy: which world points (N, 3) lie inside a movable link of the simulated arm at q."""
    return simulator.inside(q, points)

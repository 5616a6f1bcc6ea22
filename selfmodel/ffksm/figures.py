"""Pictures of a self-model run: mask grids, the predicted against the true 3-D body, training curves."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import torch  # noqa: E402

from selfmodel.base.atomic import atomic_write  # noqa: E402


def _save(fig, path: Path) -> None:
    atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=110, bbox_inches="tight"))
    plt.close(fig)


def mask_grid(gt: torch.Tensor, pred: torch.Tensor, path: Path) -> None:
    """Rows: ground-truth mask, predicted silhouette, absolute error; one column per pose."""
    n = len(gt)
    fig, axes = plt.subplots(3, n, figsize=(1.4 * n, 4.4), squeeze=False)
    for j in range(n):
        g, p = gt[j, 0].numpy(), pred[j, 0].numpy()
        for i, (img, cmap) in enumerate(((g, "gray_r"), (p, "gray_r"), (np.abs(g - p), "magma"))):
            axes[i, j].imshow(img, cmap=cmap, vmin=0, vmax=1)
            axes[i, j].set_xticks([])
            axes[i, j].set_yticks([])
        axes[2, j].set_xlabel(f"MSE {np.mean((g - p) ** 2):.4f}", fontsize=7)
    for i, label in enumerate(("ground truth", "self-model", "|error|")):
        axes[i, 0].set_ylabel(label, fontsize=8)
    _save(fig, path)


def body_scatter(examples: list[tuple[np.ndarray, np.ndarray]], path: Path) -> None:
    """Predicted occupied voxels (red) against the simulator's surface points (grey), one panel per pose."""
    fig = plt.figure(figsize=(4.2 * len(examples), 4))
    for k, (pred, true) in enumerate(examples):
        ax = fig.add_subplot(1, len(examples), k + 1, projection="3d")
        ax.scatter(*true.T, s=1, c="0.6", label="simulator surface")
        if len(pred):
            ax.scatter(*pred.T, s=3, c="tab:red", alpha=0.5, label="self-model (occupied)")
        ax.set_xlabel("x")
        ax.set_ylabel("y")
        ax.set_zlabel("z")
        ax.legend(fontsize=7, loc="upper left")
    _save(fig, path)


def training_curves(run_dir: Path, path: Path) -> bool:
    """Training loss and validation MSE from the CSV logger's metrics.csv, if the run has one."""
    files = sorted(Path(run_dir).glob("csv/**/metrics.csv"))
    if not files:
        return False
    df = pd.read_csv(files[-1])
    fig, ax = plt.subplots(figsize=(6, 3.5))
    for col, label in (
        ("train/loss", "train loss (weighted rays)"),
        ("val/mask_mse", "val mask MSE"),
        ("val/gt_mask_mse", "val MSE vs ground truth"),
    ):
        if col in df and df[col].notna().any():
            d = df[["step", col]].dropna()
            ax.plot(d["step"], d[col], label=label, marker="o" if col.startswith("val") else None, ms=3)
    ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.legend(fontsize=8)
    _save(fig, path)
    return True

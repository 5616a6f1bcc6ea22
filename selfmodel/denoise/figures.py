"""A picture of what a denoiser does: clean, corrupted, restored, and the colour-threshold mask after it."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import torch  # noqa: E402

from selfmodel.base.atomic import atomic_write  # noqa: E402


def denoise_grid(clean, noisy, out, mask, gt, path: Path) -> None:
    """Rows: clean, corrupted, denoised, mask after denoising (red: wrong against the ground truth)."""
    n = len(clean)
    fig, axes = plt.subplots(4, n, figsize=(1.5 * n, 6.2), squeeze=False)
    for j in range(n):
        err = torch.stack(
            [
                (mask[j, 0] != gt[j, 0]).float(),
                mask[j, 0] * (mask[j, 0] == gt[j, 0]),
                torch.zeros_like(mask[j, 0]),
            ],
            -1,
        )
        for i, img in enumerate(
            (clean[j].permute(1, 2, 0), noisy[j].permute(1, 2, 0), out[j].permute(1, 2, 0), err)
        ):
            axes[i, j].imshow(img.numpy().clip(0, 1))
            axes[i, j].set_xticks([])
            axes[i, j].set_yticks([])
    for i, label in enumerate(("clean", "corrupted", "denoised", "mask (red: wrong)")):
        axes[i, 0].set_ylabel(label, fontsize=8)
    atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=110, bbox_inches="tight"))
    plt.close(fig)

"""Colourised masks (blue background, red robot) and picture grids written as PNG."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np
import torch

from selfmodel.base.atomic import atomic_write_bytes

BACKGROUND_COLOR = (0.0, 0.0, 1.0)  # blue
ROBOT_COLOR = (1.0, 0.0, 0.0)  # red


def colorize_mask(mask: torch.Tensor) -> torch.Tensor:
    """(B, 1, H, W) mask in {0, 1} (thresholded at 0.5) -> (B, 3, H, W) RGB: blue background, red robot."""
    if mask.ndim != 4 or mask.shape[1] != 1:
        raise ValueError(f"expected a mask of shape (B, 1, H, W), got {tuple(mask.shape)}")
    robot = (mask > 0.5).float()
    bg = torch.tensor(BACKGROUND_COLOR, device=mask.device).view(1, 3, 1, 1)
    fg = torch.tensor(ROBOT_COLOR, device=mask.device).view(1, 3, 1, 1)
    return robot * fg + (1 - robot) * bg


def picture_grid(columns: Sequence[torch.Tensor], pad: int = 2, scale: int = 2) -> torch.Tensor:
    """Tile columns of images side by side, one row per sample.

    Args:
        columns: each (B, 3, H, W) in [0, 1] or (B, 1, H, W) masks (colourised); same B, H, W.
        pad: white pixels between tiles; scale: nearest-neighbour upscaling of every tile.

    Returns:
        (3, B * (scale H + pad) + pad, C * (scale W + pad) + pad) image in [0, 1].
    """
    if not columns:
        raise ValueError("picture_grid needs at least one column")
    tiles = [colorize_mask(c) if c.shape[1] == 1 else c for c in columns]
    b, _, h, w = tiles[0].shape
    for t in tiles:
        if t.shape != (b, 3, h, w):
            raise ValueError(f"all columns must have shape ({b}, 3, {h}, {w}), got {tuple(t.shape)}")
    sh, sw = h * scale, w * scale
    out = torch.ones(3, b * (sh + pad) + pad, len(tiles) * (sw + pad) + pad)
    for j, t in enumerate(tiles):
        big = t.detach().float().cpu().clamp(0, 1).repeat_interleave(scale, 2).repeat_interleave(scale, 3)
        for i in range(b):
            y, x = pad + i * (sh + pad), pad + j * (sw + pad)
            out[:, y : y + sh, x : x + sw] = big[i]
    return out


def save_png(image: torch.Tensor, path: str | os.PathLike) -> Path:
    """Write a (3, H, W) image in [0, 1] as an 8-bit PNG (atomically)."""
    if image.ndim != 3 or image.shape[0] != 3:
        raise ValueError(f"expected an image of shape (3, H, W), got {tuple(image.shape)}")
    arr = (image.detach().cpu().clamp(0, 1).permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)
    ok, buf = cv2.imencode(".png", cv2.cvtColor(arr, cv2.COLOR_RGB2BGR))
    if not ok:
        raise ValueError(f"could not encode a PNG for {path}")
    return atomic_write_bytes(path, buf.tobytes())


def save_segmentation_grid(
    path: str | os.PathLike,
    image: torch.Tensor,
    masks: dict[str, torch.Tensor],
    target: torch.Tensor,
    max_rows: int = 8,
) -> Path:
    """PNG, one row per sample: the image, each segmenter's mask (in ``masks`` order), the ground truth."""
    n = min(max_rows, image.shape[0])
    columns = [image[:n], *(m[:n] for m in masks.values()), target[:n]]
    return save_png(picture_grid(columns), path)

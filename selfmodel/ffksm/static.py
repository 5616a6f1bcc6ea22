"""What never moves: pixels that are robot in (nearly) every training frame, e.g. a base or a mount in the mask.

Why: the self-model's field turns with the joints (the virtual frame rotates query points by joints 0 and 1), so
a part that stands still in the world appears to move in the field's frame and is learned as a haze averaged
over rotations. With one fixed camera, a static part is a fixed set of pixels: those whose mask is on in at
least ``threshold`` of the training frames. They are predicted as robot directly, and the field's silhouette
is composited over them: ``pixel = 1 - (1 - field) (1 - static)``, so the field gets no gradient there and
spends its capacity on what moves.

Example:
    >>> masks = torch.zeros(10, 1, 4, 4); masks[:, :, 3, :] = 1
    >>> constant_pixels(masks, 0.95).reshape(4, 4)[3].all()
    tensor(True)
"""

from __future__ import annotations

import torch
from torch import nn


def constant_pixels(masks: torch.Tensor, threshold: float = 0.95) -> torch.Tensor:
    """(H*W,) bool: pixels on in at least ``threshold`` of the masks (B, 1, H, W) in {0, 1}."""
    if not 0.0 < threshold <= 1.0:
        raise ValueError(f"static threshold must be in (0, 1], got {threshold}")
    if masks.ndim != 4 or masks.shape[1] != 1:
        raise ValueError(f"masks must be (B, 1, H, W), got {tuple(masks.shape)}")
    return (masks.float().mean(0).flatten() >= threshold - 1e-9)


def composite_static(pred: torch.Tensor, static: torch.Tensor) -> torch.Tensor:
    """Silhouette values ``pred`` (any shape) with the static pixels ``static`` (same shape, bool) on."""
    s = static.to(pred.dtype)
    return 1.0 - (1.0 - pred) * (1.0 - s)


class StaticParts(nn.Module):
    """Holds the static pixels of a fixed camera (empty: none known yet); travels with the checkpoint."""

    def __init__(self) -> None:
        super().__init__()
        self.register_buffer("pixels", torch.zeros(0, dtype=torch.bool))

    @property
    def known(self) -> bool:
        return self.pixels.numel() > 0

    def set(self, pixels: torch.Tensor) -> None:
        self.pixels = pixels.to(device=self.pixels.device, dtype=torch.bool).flatten().clone()

    def at(self, idx: torch.Tensor) -> torch.Tensor:
        """(P, R) bool: whether the pixels at flat indices ``idx`` are static (all False when none known)."""
        if not self.known:
            return torch.zeros(idx.shape, dtype=torch.bool, device=idx.device)
        return self.pixels[idx]

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):  # noqa: ANN001, ANN002, ANN003
        key = prefix + "pixels"
        if key in state_dict:  # its size is the camera's pixel count, unknown until loaded
            self.pixels = torch.zeros_like(state_dict[key])
        else:  # a checkpoint without static parts: none known
            state_dict[key] = torch.zeros(0, dtype=torch.bool)
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

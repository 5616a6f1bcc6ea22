"""Shared pieces of the denoisers: input validation, the identity filter and the name registry."""

from __future__ import annotations

import torch
from torch import nn

#: Filters ``denoise=`` accepts (config names); ``auto`` routes to the others.
DENOISERS: tuple[str, ...] = (
    "none",
    "wiener",
    "median",
    "nlm",
    "median_iftsvm",
    "nlm_iftsvm",
    "matched",
    "auto",
)


def check_image(x: torch.Tensor) -> None:
    """Raise ValueError unless ``x`` is a floating (B, C, H, W) tensor."""
    if not isinstance(x, torch.Tensor) or x.ndim != 4:
        shape = tuple(x.shape) if isinstance(x, torch.Tensor) else type(x).__name__
        raise ValueError(f"expected an image batch of shape (B, C, H, W), got {shape}")
    if not x.is_floating_point():
        raise ValueError(f"expected a floating image in [0, 1], got dtype {x.dtype}")


def check_denoiser_name(name: str) -> str:
    """Return ``name`` if it is a known filter, else raise a one-line ValueError listing the allowed ones."""
    if name not in DENOISERS:
        raise ValueError(f"unknown denoiser {name!r}; allowed: {', '.join(DENOISERS)}")
    return name


class Identity(nn.Module):
    """``denoise=none``: (B, C, H, W) → the same tensor."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        check_image(x)
        return x

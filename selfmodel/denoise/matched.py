"""``denoise=matched``: the filter for the corruption the run applied, at its known level.

This is the paper's "manually applied" denoising of the FFKSM baseline: a person who knows the corruption picks
the filter by hand. ``denoise=auto`` does the same from the image alone.
"""

from __future__ import annotations

import torch
from torch import nn

from selfmodel.denoise.base import Identity
from selfmodel.denoise.median import Median
from selfmodel.denoise.nlm import NLM
from selfmodel.denoise.wiener import Wiener


def matched_filter(noise: nn.Module | None, median_size: int = 3) -> nn.Module:
    """The filter matched to a fixed corruption module of ``selfmodel.corrupt.noise`` (None: no corruption)."""
    kind = "none" if noise is None else getattr(noise, "kind", None)
    if kind == "none":
        return Identity()
    if kind == "blur":
        return Wiener(sigma=noise.sigma, kernel_size=noise.kernel_size)
    if kind == "sp":
        return Median(median_size)
    if kind == "gauss":
        return NLM(sigma=noise.sigma)
    raise ValueError(
        f"denoise=matched needs a fixed corruption (noise=none|blur|sp|gauss), got {type(noise).__name__}; "
        "use denoise=auto for corruptions drawn per sample"
    )


class MatchedDenoiser(nn.Module):
    """Applies :func:`matched_filter` of ``noise``; ``forward(x)`` on (B, 3, H, W) in [0, 1]."""

    def __init__(self, noise: nn.Module | None = None, median_size: int = 3) -> None:
        super().__init__()
        self.filter = matched_filter(noise, median_size)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.filter(x)

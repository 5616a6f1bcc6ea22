"""The identity filter (``denoise=none``): the images as they come, checked like every other filter's input."""

from __future__ import annotations

import torch
from torch import nn

from selfmodel.base.checks import check_image


class Identity(nn.Module):
    """``denoise=none``: (B, C, H, W) → the same tensor.

    Example:
        >>> x = torch.rand(1, 3, 8, 8)
        >>> Identity()(x) is x
        True
    """

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        check_image(x)
        return x

"""FFKSM's colour-threshold segmenter: the baseline that assumes a white background.

FFKSM prints the movable links black in front of a white wall and keeps every pixel that is dark in all
three channels. The white base is bright and so falls out of the mask by construction. Nothing here knows
about clutter: in front of dark or saturated backgrounds the mask is wrong, which is what the study measures.
"""

from __future__ import annotations

import torch
from torch import nn


def color_threshold_mask(image: torch.Tensor, threshold: float = 0.35) -> torch.Tensor:
    """Robot mask by thresholding brightness.

    Args:
        image: (B, 3, H, W) RGB in [0, 1].
        threshold: a pixel is robot when every channel is below it.

    Returns:
        (B, 1, H, W) float mask in {0, 1}.
    """
    if image.ndim != 4 or image.shape[1] != 3:
        raise ValueError(f"expected an image of shape (B, 3, H, W), got {tuple(image.shape)}")
    if not 0.0 < threshold < 1.0:
        raise ValueError(f"threshold must be in (0, 1), got {threshold}")
    return (image.amax(dim=1, keepdim=True) < threshold).to(image.dtype)


def soft_color_threshold_mask(image: torch.Tensor, threshold: float = 0.35, temperature: float = 0.03) -> torch.Tensor:
    """Differentiable colour threshold: sigmoid((threshold - max_c image) / temperature), (B, 1, H, W) in (0, 1).

    Lets a loss behind the mask (the self-model's) reach the parameters of the denoiser in front of it.
    """
    if not temperature > 0:
        raise ValueError(f"temperature (tau) must be > 0, got {temperature}")
    return torch.sigmoid((threshold - image.amax(dim=1, keepdim=True)) / temperature)


class ColorThresholdSegmenter(nn.Module):
    """Module form of :func:`color_threshold_mask` (``segment=color``).

    Args:
        threshold: a pixel is robot when every channel is below it.
        temperature: > 0 makes the mask soft (:func:`soft_color_threshold_mask`) whenever gradients are being
            recorded, for task-aware training of the denoiser through the self-model; 0 (FFKSM) is always hard.
    """

    def __init__(self, threshold: float = 0.35, temperature: float = 0.0) -> None:
        super().__init__()
        if not 0.0 < threshold < 1.0:
            raise ValueError(f"segment.threshold must be in (0, 1), got {threshold}")
        if temperature < 0:
            raise ValueError(f"segment.temperature must be >= 0, got {temperature}")
        self.threshold = threshold
        self.temperature = temperature

    def forward(self, image: torch.Tensor, reference: torch.Tensor | None = None) -> torch.Tensor:
        if self.temperature > 0 and torch.is_grad_enabled():
            return soft_color_threshold_mask(image, self.threshold, self.temperature)
        return color_threshold_mask(image, self.threshold)

"""Corruption detector: the type and level of each image's corruption from the image alone (for ``denoise=auto``,
:mod:`selfmodel.denoise.auto`, which routes each image to its filter).

Decision order, each test robust to the corruptions after it:
1. salt-and-pepper: pixels exactly 0 or 1 in every channel that stand out from their 3×3 median
   (Gaussian noise is per channel and its clipped pixels sit among clipped neighbours; blur makes no isolated
   extremes);
2. Gaussian noise: σ from the MAD of the finest Haar diagonal coefficients (near 0 for clean or blurred
   renders). Fine textures in clutter (stripes, fractal noise) read as noise there too, so an image whose
   finest detail is not white (:func:`noise_texture_stats`: the diagonal band much weaker than the next
   coarser one, or the three finest bands unequal) is called noisy only if its chroma bands are clearly noisy
   as well, and any image only if its chroma σ also passes the threshold (where it can be measured): the
   corruption is independent per channel, a texture mostly moves the channels together;
3. blur: σ from the re-blur ratio of the sharpest edges (clean renders have step edges, σ ≈ 0).
The thresholds are the smallest levels worth filtering: an image below all three is left alone.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import nn

from selfmodel.base.checks import check_image
from selfmodel.corrupt.noise import CORRUPTIONS
from selfmodel.denoise.estimate import estimate_blur_sigma, estimate_noise_sigma, impulse_fraction

NONE, BLUR, SP, GAUSS = (CORRUPTIONS.index(k) for k in ("none", "blur", "sp", "gauss"))


class Detection(NamedTuple):
    """Per image: ``kind`` (B,) long index into ``selfmodel.corrupt.noise.CORRUPTIONS``; ``level`` (B,) float
    (blur σ in px, sp density p, or Gaussian σ in 0–255; 0 for none); the three raw estimates; and the texture
    evidence of :func:`noise_texture_stats` (``textured`` (B,) bool, ``chroma_sigma`` (B,), NaN where unknown)."""

    kind: torch.Tensor
    level: torch.Tensor
    sp_p: torch.Tensor
    noise_sigma: torch.Tensor
    blur_sigma: torch.Tensor
    textured: torch.Tensor | None = None
    chroma_sigma: torch.Tensor | None = None


def _haar(x: torch.Tensor) -> tuple[torch.Tensor, ...]:
    """Orthonormal 2×2 Haar bands (LL, HL, LH, HH) of (…, H, W) with even H, W."""
    a, b, c, d = x[..., 0::2, 0::2], x[..., 0::2, 1::2], x[..., 1::2, 0::2], x[..., 1::2, 1::2]
    return (a + b + c + d) / 2, (a - b + c - d) / 2, (a + b - c - d) / 2, (a - b - c + d) / 2


def _mad_sigma(v: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    v = torch.where(valid, v.abs(), torch.full_like(v, float("nan"))).flatten(1)
    return torch.nanmedian(v, dim=1).values / 0.6744897501960817


def noise_texture_stats(x: torch.Tensor, min_blocks: int = 64) -> tuple[torch.Tensor, ...]:
    """Is the finest detail of each image white noise? (B, 3, H, W) in [0, 1] → three (B,) tensors.

    On 2×2 (and 4×4) blocks unclipped in a channel, robust σ (MAD) of the orthonormal Haar bands:
    - ``whiteness``: σ(HH at level 2) / σ(HH at level 1): ≈ 1 for white noise, ≥ 2 for 1/f-like textures;
    - ``anisotropy``: max / min of σ(HL, LH, HH) at level 1: ≈ 1 for noise, large for stripes;
    - ``chroma_sigma``: σ (0–255) of the level-1 HH of the two orthonormal chroma combinations
      (R − G)/√2 and (R + G − 2B)/√6, on blocks unclipped in every channel: equal to the noise σ for noise
      independent per channel, small for textures that move the channels together.
    NaN where fewer than ``min_blocks`` blocks qualify (no evidence either way).
    """
    check_image(x)
    x = x.detach().float()
    H, W = x.shape[-2:]
    x = x[..., : H // 4 * 4, : W // 4 * 4]
    inside = ((x > 0) & (x < 1)).float()
    ok1 = -F.max_pool2d(-inside, 2) > 0  # block unclipped in that channel
    ok2 = -F.max_pool2d(-ok1.float(), 2) > 0
    ll, hl, lh, hh = _haar(x)
    hh2 = _haar(ll)[3]
    s_hh, s_hl, s_lh = _mad_sigma(hh, ok1), _mad_sigma(hl, ok1), _mad_sigma(lh, ok1)
    bands = torch.stack([s_hh, s_hl, s_lh])
    enough1 = ok1.flatten(1).sum(1) >= min_blocks
    enough2 = ok2.flatten(1).sum(1) >= min_blocks
    nan = torch.full_like(s_hh, float("nan"))
    whiteness = torch.where(enough2, _mad_sigma(hh2, ok2) / s_hh.clamp_min(1e-9), nan)
    anisotropy = torch.where(enough1, bands.amax(0) / bands.amin(0).clamp_min(1e-9), nan)
    if x.shape[1] != 3:
        return whiteness, anisotropy, nan
    all_ok = ok1.all(dim=1, keepdim=True)
    chroma = torch.cat([(hh[:, :1] - hh[:, 1:2]) / 2**0.5, (hh[:, :1] + hh[:, 1:2] - 2 * hh[:, 2:]) / 6**0.5], 1)
    enough_c = all_ok.flatten(1).sum(1) >= min_blocks
    chroma_sigma = torch.where(enough_c, _mad_sigma(chroma, all_ok.expand_as(chroma)) * 255.0, nan)
    return whiteness, anisotropy, chroma_sigma


def detect_corruption(
    x: torch.Tensor,
    sp_threshold: float = 0.004,
    noise_threshold: float = 4.0,
    blur_threshold: float = 0.55,
    texture_whiteness: float = 2.0,
    texture_anisotropy: float = 2.0,
    chroma_threshold: float = 8.0,
) -> Detection:
    """Name the corruption of each image of ``x`` ((B, C, H, W) in [0, 1]) and estimate its level.

    Args:
        sp_threshold: minimum impulse density p to call salt-and-pepper.
        noise_threshold: minimum Gaussian σ (0–255) to call Gaussian noise.
        blur_threshold: minimum blur σ (px) to call blur.
        texture_whiteness, texture_anisotropy: above either (:func:`noise_texture_stats`), the finest detail
            is texture rather than white noise;
        chroma_threshold: a textured image is called noisy only if its chroma σ (0–255) exceeds this.
    """
    check_image(x)
    p = impulse_fraction(x)
    sn = estimate_noise_sigma(x)
    sb = estimate_blur_sigma(x)
    whiteness, anisotropy, chroma = noise_texture_stats(x)
    textured = (whiteness > texture_whiteness) | (anisotropy > texture_anisotropy)
    # Noise independent per channel shows in the chroma bands too (where enough blocks are unclipped to tell).
    chroma_ok = chroma.isnan() | (chroma > noise_threshold)
    noisy = (sn > noise_threshold) & chroma_ok & ~(textured & ~(chroma > chroma_threshold))
    kind = torch.full_like(p, NONE, dtype=torch.long)
    kind = torch.where(sb > blur_threshold, torch.full_like(kind, BLUR), kind)
    kind = torch.where(noisy, torch.full_like(kind, GAUSS), kind)
    kind = torch.where(p > sp_threshold, torch.full_like(kind, SP), kind)
    level = torch.zeros_like(p)
    level = torch.where(kind == BLUR, sb, level)
    level = torch.where(kind == GAUSS, sn, level)
    level = torch.where(kind == SP, p, level)
    return Detection(kind, level, p, sn, sb, textured, chroma)


class CorruptionDetector(nn.Module):
    """Module form of :func:`detect_corruption` (same thresholds): ``forward(x) -> Detection``."""

    def __init__(
        self,
        sp_threshold: float = 0.004,
        noise_threshold: float = 4.0,
        blur_threshold: float = 0.55,
        texture_whiteness: float = 2.0,
        texture_anisotropy: float = 2.0,
        chroma_threshold: float = 8.0,
    ) -> None:
        super().__init__()
        self.thresholds = {
            "sp_threshold": sp_threshold,
            "noise_threshold": noise_threshold,
            "blur_threshold": blur_threshold,
            "texture_whiteness": texture_whiteness,
            "texture_anisotropy": texture_anisotropy,
            "chroma_threshold": chroma_threshold,
        }
        for name, v in self.thresholds.items():
            if not float(v) >= 0:
                raise ValueError(f"denoise.detector.{name} must be >= 0, got {v}")
        self.thresholds = {k: float(v) for k, v in self.thresholds.items()}

    def forward(self, x: torch.Tensor) -> Detection:
        return detect_corruption(x, **self.thresholds)


def detect_accuracy(pred_kind: torch.Tensor, true_kind: torch.Tensor) -> float:
    """Share of images whose detected kind equals the true one (both (B,) long codes of ``CORRUPTIONS``)."""
    if pred_kind.shape != true_kind.shape:
        raise ValueError(f"pred_kind {tuple(pred_kind.shape)} and true_kind {tuple(true_kind.shape)} differ")
    return float((pred_kind == true_kind).float().mean()) if pred_kind.numel() else float("nan")

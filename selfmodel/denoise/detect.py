"""Corruption detector (type and level from the image alone) and ``denoise=auto``, which routes per image.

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

import inspect
from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import nn

from selfmodel.corrupt import CORRUPTIONS
from selfmodel.denoise.base import Identity, check_image
from selfmodel.denoise.estimate import estimate_blur_sigma, estimate_noise_sigma, impulse_fraction
from selfmodel.denoise.median import Median
from selfmodel.denoise.nlm import NLM
from selfmodel.denoise.switching_median import IFTSVMSwitchingMedian
from selfmodel.denoise.wiener import Wiener

NONE, BLUR, SP, GAUSS = (CORRUPTIONS.index(k) for k in ("none", "blur", "sp", "gauss"))

#: NLM search window of the router's Gaussian route (``denoise=nlm`` keeps 13): wider windows cost the learned
#: segmenter's masks in clutter, and 7 ties 5 on masks with more PSNR (``bench/nlm_window.py``, docs/denoise.md).
AUTO_NLM_SEARCH = 7


class Detection(NamedTuple):
    """Per image: ``kind`` (B,) long index into ``selfmodel.corrupt.CORRUPTIONS``; ``level`` (B,) float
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


#: ``denoise=auto``'s choices for salt-and-pepper images (``denoise.sp``).
SP_FILTERS = ("switching_median", "median")


class AutoDenoiser(nn.Module):
    """``denoise=auto``: detect each image's corruption and route it to its filter with the estimated level.

    blur → ``wiener(x, sigma=estimated blur σ)``; sp → the IFT-SVM switching median (``sp="switching_median"``,
    the default: 2.9–7.8 dB above the plain median on the benchmark, boundary F1 as good or better) or the
    plain median (``sp="median"``); gauss → ``nlm(x, sigma=estimated σ)``; none → x.

    Args:
        wiener, median, nlm: the filters (defaults: blind :class:`Wiener`, 3×3 :class:`Median`, :class:`NLM` with
            a ``AUTO_NLM_SEARCH`` = 7 search window).
            Any ``forward(x)`` module fits (e.g. guided NLM); one whose ``forward`` takes a second argument gets
            the detector's (B,) level there.
        switching_median: the sp filter for ``sp="switching_median"`` (default: the shipped
            :class:`~selfmodel.denoise.switching_median.IFTSVMSwitchingMedian`).
        sp: which of ``switching_median`` and ``median`` salt-and-pepper images go to. Only that one is kept,
            as ``self.median`` (so a tuned file's parameter names follow the choice).
        detector: a :class:`CorruptionDetector` (default thresholds if ``None``).
        pass_level: hand the estimated level to the filters that take it (else they estimate it themselves).
        tuned_path: a file written by ``python -m selfmodel.denoise.tune denoise=auto`` (all sub-filters'
            parameters); each sub-filter's own config node also takes ``tuned_path``.

    ``forward(x)`` returns the restored (B, C, H, W) image; the last :class:`Detection` is kept in
    ``self.last_detection`` (for ``test/detect_accuracy``), and :meth:`route` returns both.
    """

    def __init__(
        self,
        wiener: nn.Module | None = None,
        median: nn.Module | None = None,
        nlm: nn.Module | None = None,
        detector: CorruptionDetector | None = None,
        pass_level: bool = True,
        tuned_path: str | None = None,
        switching_median: nn.Module | None = None,
        sp: str = "switching_median",
    ) -> None:
        super().__init__()
        if sp not in SP_FILTERS:
            raise ValueError(f"denoise.sp must be one of {list(SP_FILTERS)}, got {sp!r}")
        self.sp = sp
        self.wiener = wiener if wiener is not None else Wiener()
        if sp == "median":
            self.median = median if median is not None else Median(3)
        else:
            self.median = switching_median if switching_median is not None else IFTSVMSwitchingMedian()
        self.nlm = nlm if nlm is not None else NLM(search_size=AUTO_NLM_SEARCH)
        self.detector = detector if detector is not None else CorruptionDetector()
        self.identity = Identity()
        self.pass_level = bool(pass_level)
        self._takes_level = {name: _takes_level(getattr(self, name)) for name in ("wiener", "nlm")}
        self.last_detection: Detection | None = None
        if tuned_path is not None:
            from selfmodel.denoise.tune import load_tuned  # tune imports the metrics; only needed here

            load_tuned(tuned_path, self)

    def route(self, x: torch.Tensor) -> tuple[torch.Tensor, Detection]:
        check_image(x)
        det = self.detector(x)
        out = [None] * x.shape[0]
        for code in (NONE, BLUR, SP, GAUSS):
            idx = (det.kind == code).nonzero().flatten()
            if idx.numel() == 0:
                continue
            xs = x[idx]
            if code in (BLUR, GAUSS):
                name = "wiener" if code == BLUR else "nlm"
                f = getattr(self, name)
                ys = f(xs, det.level[idx]) if self.pass_level and self._takes_level[name] else f(xs)
            elif code == SP:
                ys = self.median(xs)
            else:
                ys = self.identity(xs)
            for j, i in enumerate(idx.tolist()):
                out[i] = ys[j]
        return torch.stack(out), det

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y, det = self.route(x)
        self.last_detection = det
        return y


def _takes_level(module: nn.Module) -> bool:
    params = list(inspect.signature(module.forward).parameters.values())
    positional = [p for p in params if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]
    return len(positional) >= 2 or any(p.kind == p.VAR_POSITIONAL for p in params)


def detect_accuracy(pred_kind: torch.Tensor, true_kind: torch.Tensor) -> float:
    """Share of images whose detected kind equals the true one (both (B,) long codes of ``CORRUPTIONS``)."""
    if pred_kind.shape != true_kind.shape:
        raise ValueError(f"pred_kind {tuple(pred_kind.shape)} and true_kind {tuple(true_kind.shape)} differ")
    return float((pred_kind == true_kind).float().mean()) if pred_kind.numel() else float("nan")

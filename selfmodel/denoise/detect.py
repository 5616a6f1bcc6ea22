"""Corruption detector (type and level from the image alone) and ``denoise=auto``, which routes per image.

Decision order, each test robust to the corruptions after it:
1. salt-and-pepper: pixels exactly 0 or 1 in every channel that stand out from their 3×3 median
   (Gaussian noise is per channel and its clipped pixels sit among clipped neighbours; blur makes no isolated
   extremes);
2. Gaussian noise: σ from the MAD of the finest Haar diagonal coefficients (near 0 for clean or blurred
   renders);
3. blur: σ from the re-blur ratio of the sharpest edges (clean renders have step edges, σ ≈ 0).
The thresholds are the smallest levels worth filtering: an image below all three is left alone.
"""

from __future__ import annotations

import inspect
from typing import NamedTuple

import torch
from torch import nn

from selfmodel.corrupt import CORRUPTIONS
from selfmodel.denoise.base import Identity, check_image
from selfmodel.denoise.estimate import estimate_blur_sigma, estimate_noise_sigma, impulse_fraction
from selfmodel.denoise.median import Median
from selfmodel.denoise.nlm import NLM
from selfmodel.denoise.wiener import Wiener

NONE, BLUR, SP, GAUSS = (CORRUPTIONS.index(k) for k in ("none", "blur", "sp", "gauss"))


class Detection(NamedTuple):
    """Per image: ``kind`` (B,) long index into ``selfmodel.corrupt.CORRUPTIONS``; ``level`` (B,) float
    (blur σ in px, sp density p, or Gaussian σ in 0–255; 0 for none); and the three raw estimates."""

    kind: torch.Tensor
    level: torch.Tensor
    sp_p: torch.Tensor
    noise_sigma: torch.Tensor
    blur_sigma: torch.Tensor


def detect_corruption(
    x: torch.Tensor, sp_threshold: float = 0.004, noise_threshold: float = 4.0, blur_threshold: float = 0.55
) -> Detection:
    """Name the corruption of each image of ``x`` ((B, C, H, W) in [0, 1]) and estimate its level.

    Args:
        sp_threshold: minimum impulse density p to call salt-and-pepper.
        noise_threshold: minimum Gaussian σ (0–255) to call Gaussian noise.
        blur_threshold: minimum blur σ (px) to call blur.
    """
    check_image(x)
    p = impulse_fraction(x)
    sn = estimate_noise_sigma(x)
    sb = estimate_blur_sigma(x)
    kind = torch.full_like(p, NONE, dtype=torch.long)
    kind = torch.where(sb > blur_threshold, torch.full_like(kind, BLUR), kind)
    kind = torch.where(sn > noise_threshold, torch.full_like(kind, GAUSS), kind)
    kind = torch.where(p > sp_threshold, torch.full_like(kind, SP), kind)
    level = torch.zeros_like(p)
    level = torch.where(kind == BLUR, sb, level)
    level = torch.where(kind == GAUSS, sn, level)
    level = torch.where(kind == SP, p, level)
    return Detection(kind, level, p, sn, sb)


class CorruptionDetector(nn.Module):
    """Module form of :func:`detect_corruption`: ``forward(x) -> Detection``."""

    def __init__(
        self, sp_threshold: float = 0.004, noise_threshold: float = 4.0, blur_threshold: float = 0.55
    ) -> None:
        super().__init__()
        for name, v in (
            ("sp_threshold", sp_threshold),
            ("noise_threshold", noise_threshold),
            ("blur_threshold", blur_threshold),
        ):
            if not float(v) >= 0:
                raise ValueError(f"denoise.detector.{name} must be >= 0, got {v}")
        self.sp_threshold, self.noise_threshold = float(sp_threshold), float(noise_threshold)
        self.blur_threshold = float(blur_threshold)

    def forward(self, x: torch.Tensor) -> Detection:
        return detect_corruption(x, self.sp_threshold, self.noise_threshold, self.blur_threshold)


class AutoDenoiser(nn.Module):
    """``denoise=auto``: detect each image's corruption and route it to its filter with the estimated level.

    blur → ``wiener(x, sigma=estimated blur σ)``; sp → ``median(x)`` (a :class:`Median`, or any module with
    ``forward(x)`` such as the IFT-SVM switching median); gauss → ``nlm(x, sigma=estimated σ)``; none → x.

    Args:
        wiener, median, nlm: the filters (defaults: blind :class:`Wiener`, 3×3 :class:`Median`, :class:`NLM`).
            Any ``forward(x)`` module fits (e.g. the IFT-SVM switching median or guided NLM); one whose
            ``forward`` takes a second argument gets the detector's (B,) level there.
        detector: a :class:`CorruptionDetector` (default thresholds if ``None``).
        pass_level: hand the estimated level to the filters that take it (else they estimate it themselves).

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
    ) -> None:
        super().__init__()
        self.wiener = wiener if wiener is not None else Wiener()
        self.median = median if median is not None else Median(3)
        self.nlm = nlm if nlm is not None else NLM()
        self.detector = detector if detector is not None else CorruptionDetector()
        self.identity = Identity()
        self.pass_level = bool(pass_level)
        self._takes_level = {name: _takes_level(getattr(self, name)) for name in ("wiener", "nlm")}
        self.last_detection: Detection | None = None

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

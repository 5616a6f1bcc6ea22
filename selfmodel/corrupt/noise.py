"""Image corruptions of the paper's section II: Gaussian blur, salt-and-pepper and additive Gaussian noise.

Images are (B, C, H, W) float tensors in [0, 1]; noise levels are in the paper's 0–255 units. Every random
function takes an explicit ``torch.Generator`` (or ``None`` for a fresh, unseeded one) and never touches the
global RNG: the data module seeds one generator per sample, so a test set is identical across runs. The
Gaussian taps and the separable blur are kornia's (``get_gaussian_kernel1d``, ``gaussian_blur2d``): the same
numbers as the project's own code had, bit for bit (``tests/denoise/test_corrupt.py``), about three times faster.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
from kornia.filters import gaussian_blur2d, get_gaussian_kernel1d
from torch import nn

from selfmodel.base.checks import check_image, check_in_range, check_nonnegative, check_odd

#: Corruption names in the order of their integer codes (``RandomCorruption`` reports codes).
CORRUPTIONS: tuple[str, ...] = ("none", "blur", "sp", "gauss")


def default_kernel_size(sigma: float) -> int:
    """Odd kernel size ``2 * ceil(3 sigma) + 1`` (the paper's k = ceil(3 sigma)); at least 1."""
    return 2 * math.ceil(3.0 * float(sigma)) + 1


def _check_kernel_size(kernel_size: int | None, sigma: float, name: str = "kernel_size") -> int:
    return default_kernel_size(sigma) if kernel_size is None else check_odd(name, kernel_size)


def gaussian_kernel1d(
    sigma: float | torch.Tensor, kernel_size: int, dtype: torch.dtype = torch.float32, device=None
) -> torch.Tensor:
    """Normalised 1-D Gaussian taps ``exp(-i^2 / 2 sigma^2)`` for i in [-k, k], k = kernel_size // 2 (kornia's
    ``get_gaussian_kernel1d``).

    The paper's 2-D kernel ``G_sigma(i, j) = exp(-(i^2 + j^2) / 2 sigma^2) / (2 pi sigma^2)`` is the outer
    product of two of these; we normalise the truncated kernel to sum 1 so that blur keeps the mean brightness
    (the continuous constant 1/(2 pi sigma^2) sums to slightly less than 1 on a truncated, sampled window).
    ``sigma`` may be a tensor (differentiable); sigma = 0 gives the identity tap.

    Returns:
        (kernel_size,) tensor summing to 1.

    Example:
        >>> gaussian_kernel1d(1.0, 3).sum().item()
        1.0
    """
    if not isinstance(sigma, torch.Tensor) and float(sigma) == 0.0:
        return (torch.arange(kernel_size, device=device) == kernel_size // 2).to(dtype)
    sigma_t = torch.as_tensor(sigma, dtype=dtype, device=device).clamp_min(1e-6).reshape(1, 1)
    return get_gaussian_kernel1d(kernel_size, sigma_t)[0]


def gaussian_kernel2d(sigma: float, kernel_size: int | None = None, dtype: torch.dtype = torch.float32):
    """The normalised (kernel_size, kernel_size) Gaussian PSF used by :func:`gaussian_blur`."""
    sigma = check_nonnegative("sigma", sigma)
    k = _check_kernel_size(kernel_size, sigma)
    g = gaussian_kernel1d(sigma, k, dtype)
    return torch.outer(g, g)


def gaussian_blur(x: torch.Tensor, sigma: float, kernel_size: int | None = None) -> torch.Tensor:
    """Gaussian blur ``I * G_sigma`` (paper eq. 1), separable, reflect border (OpenCV's BORDER_REFLECT_101):
    kornia's ``gaussian_blur2d``.

    Args:
        x: (B, C, H, W) in [0, 1].
        sigma: standard deviation in pixels, >= 0.
        kernel_size: odd window side 2k + 1; default ``2 * ceil(3 sigma) + 1``.

    Returns:
        (B, C, H, W) in [0, 1].
    """
    check_image(x, floating=False)
    sigma = check_nonnegative("sigma", sigma)
    k = _check_kernel_size(kernel_size, sigma)
    if k == 1 or sigma == 0.0:
        return x.clone()
    if k // 2 >= min(x.shape[-2:]):
        derived = f" (for sigma {sigma:g}: 2 * ceil(3 sigma) + 1)" if kernel_size is None else ""
        raise ValueError(f"kernel_size {k}{derived} too large for an image of size {tuple(x.shape[-2:])}")
    return gaussian_blur2d(x, (k, k), (sigma, sigma), border_type="reflect", separable=True)


def salt_and_pepper(x: torch.Tensor, p: float, generator: torch.Generator | None = None) -> torch.Tensor:
    """Salt-and-pepper noise (paper eq. 3): each pixel (all channels) becomes 0 w.p. p/2, 1 w.p. p/2.

    Args:
        x: (B, C, H, W) in [0, 1].
        p: noise density in [0, 1].
        generator: source of randomness (one draw per pixel, shared by the channels).

    Returns:
        (B, C, H, W) in [0, 1].
    """
    check_image(x, floating=False)
    p = check_in_range("p", p, 0.0, 1.0)
    B, _, H, W = x.shape
    u = torch.rand((B, 1, H, W), generator=generator, dtype=torch.float64, device=x.device)
    out = x.clone()
    out = torch.where(u < p / 2, torch.zeros_like(x), out)
    return torch.where((u >= p / 2) & (u < p), torch.ones_like(x), out)


def gaussian_noise(
    x: torch.Tensor, sigma: float, generator: torch.Generator | None = None, clip: bool = True
) -> torch.Tensor:
    """Additive zero-mean Gaussian noise ``clip(I + N(0, sigma^2), 0, 255)`` (paper eq. 4), per channel.

    Args:
        x: (B, C, H, W) in [0, 1].
        sigma: standard deviation in 0–255 units (the image is in [0, 1], so sigma / 255 is added).
        generator: source of randomness.
        clip: clip to [0, 1] (the paper's clip); ``False`` only to inspect the unclipped noise.

    Returns:
        (B, C, H, W), in [0, 1] when ``clip``.
    """
    check_image(x, floating=False)
    sigma = check_nonnegative("sigma", sigma)
    n = torch.randn(x.shape, generator=generator, dtype=x.dtype, device=x.device)
    y = x + n * (sigma / 255.0)
    return y.clamp(0.0, 1.0) if clip else y


class NoCorruption(nn.Module):
    """``noise=none``: returns the image unchanged."""

    kind = "none"

    def forward(self, x: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        check_image(x, floating=False)
        return x


class GaussianBlur(nn.Module):
    """``noise=blur``: :func:`gaussian_blur` with sigma (px) and odd kernel size (default 2ceil(3σ)+1)."""

    kind = "blur"

    def __init__(self, sigma: float = 1.5, kernel_size: int | None = None) -> None:
        super().__init__()
        self.sigma = check_nonnegative("noise.sigma", sigma)
        self.kernel_size = _check_kernel_size(kernel_size, self.sigma, "noise.kernel_size")
        self._given_kernel = kernel_size is not None  # a refusal says where a derived size came from

    def forward(self, x: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        return gaussian_blur(x, self.sigma, self.kernel_size if self._given_kernel else None)


class SaltAndPepper(nn.Module):
    """``noise=sp``: :func:`salt_and_pepper` with density p in [0, 1]."""

    kind = "sp"

    def __init__(self, p: float = 0.1) -> None:
        super().__init__()
        self.p = check_in_range("noise.p", p, 0.0, 1.0)

    def forward(self, x: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        return salt_and_pepper(x, self.p, generator)


class GaussianNoise(nn.Module):
    """``noise=gauss``: :func:`gaussian_noise` with sigma in 0–255 units."""

    kind = "gauss"

    def __init__(self, sigma: float = 25.0) -> None:
        super().__init__()
        self.sigma = check_nonnegative("noise.sigma", sigma)

    def forward(self, x: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        return gaussian_noise(x, self.sigma, generator)


class CorruptionSample(NamedTuple):
    """What :meth:`RandomCorruption.sample` returns: the images and, per sample, what was applied."""

    image: torch.Tensor  # (B, C, H, W) in [0, 1]
    kind: torch.Tensor  # (B,) long, index into CORRUPTIONS
    level: torch.Tensor  # (B,) float: blur sigma (px), sp p, or gauss sigma (0-255); 0 for none


def _check_range(name: str, r) -> tuple[float, float]:
    lo, hi = (float(v) for v in r)
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo < 0 or hi < lo:
        raise ValueError(f"{name} must be a range [lo, hi] with 0 <= lo <= hi, got {list(r)}")
    return lo, hi


class RandomCorruption(nn.Module):
    """``noise=random``: a corruption type and level drawn per sample (to train segmenters and the detector).

    Args:
        kinds: corruption names to draw from uniformly (subset of ``CORRUPTIONS``).
        blur_sigma, sp_p, gauss_sigma: [lo, hi] ranges of the level, drawn uniformly.
        kernel_size: blur kernel size (odd) or ``None`` for 2ceil(3σ)+1 per sample.

    ``forward(x, generator)`` returns only the image (the ``noise`` contract); ``sample(x, generator)`` also
    returns which corruption and level each sample got (:class:`CorruptionSample`).
    """

    def __init__(
        self,
        kinds: tuple[str, ...] | list[str] = CORRUPTIONS,
        blur_sigma: tuple[float, float] | list[float] = (0.8, 3.0),
        sp_p: tuple[float, float] | list[float] = (0.02, 0.3),
        gauss_sigma: tuple[float, float] | list[float] = (8.0, 50.0),
        kernel_size: int | None = None,
    ) -> None:
        super().__init__()
        kinds = tuple(kinds)
        if not kinds or any(k not in CORRUPTIONS for k in kinds):
            raise ValueError(
                f"noise.kinds must be a non-empty subset of {list(CORRUPTIONS)}, got {list(kinds)}"
            )
        self.kinds = kinds
        self.blur_sigma = _check_range("noise.blur_sigma", blur_sigma)
        self.sp_p = _check_range("noise.sp_p", sp_p)
        if self.sp_p[1] > 1.0:
            raise ValueError(f"noise.sp_p must lie within [0, 1], got {list(sp_p)}")
        self.gauss_sigma = _check_range("noise.gauss_sigma", gauss_sigma)
        if kernel_size is not None:
            _check_kernel_size(kernel_size, 0.0, "noise.kernel_size")
        self.kernel_size = kernel_size

    def sample(self, x: torch.Tensor, generator: torch.Generator | None = None) -> CorruptionSample:
        check_image(x, floating=False)
        B = x.shape[0]
        pick = torch.randint(len(self.kinds), (B,), generator=generator)
        u = torch.rand(B, generator=generator, dtype=torch.float64)
        ranges = {"none": (0.0, 0.0), "blur": self.blur_sigma, "sp": self.sp_p, "gauss": self.gauss_sigma}
        out, kinds, levels = [], [], []
        for b in range(B):
            name = self.kinds[int(pick[b])]
            lo, hi = ranges[name]
            level = lo + float(u[b]) * (hi - lo)
            xb = x[b : b + 1]
            if name == "blur":
                ks = self.kernel_size if self.kernel_size is not None else default_kernel_size(level)
                xb = gaussian_blur(xb, level, ks)
            elif name == "sp":
                xb = salt_and_pepper(xb, level, generator)
            elif name == "gauss":
                xb = gaussian_noise(xb, level, generator)
            out.append(xb)
            kinds.append(CORRUPTIONS.index(name))
            levels.append(level)
        return CorruptionSample(
            torch.cat(out), torch.tensor(kinds, dtype=torch.long), torch.tensor(levels, dtype=torch.float32)
        )

    def forward(self, x: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        return self.sample(x, generator).image


def corruption_code(module: nn.Module) -> int:
    """Index into ``CORRUPTIONS`` of a fixed corruption module's ``kind`` (for ``test/detect_accuracy``)."""
    kind = getattr(module, "kind", None)
    if kind not in CORRUPTIONS:
        raise ValueError(f"{type(module).__name__} has no fixed corruption kind; use RandomCorruption.sample")
    return CORRUPTIONS.index(kind)

"""Blind estimates of a corruption's level from the image itself (used by blind Wiener, NLM and the detector).

- :func:`estimate_noise_sigma`: Gaussian noise σ (0–255) from the median absolute deviation of the finest
  Haar diagonal (HH) coefficients (Donoho's estimator, as ``skimage.restoration.estimate_sigma``), on 2×2
  blocks that are not clipped: clipping at 0 or 1 shrinks the noise and would bias the estimate low.
- :func:`impulse_fraction`: salt-and-pepper density p from pixels that are exactly 0 or 1 in every channel and
  differ strongly from their 3×3 median, normalised by where such an impulse would be visible at all.
- :func:`estimate_blur_sigma`: Gaussian blur σ (pixels) by re-blurring (Zhuo & Sim, Pattern Recognition
  2011): at an edge blurred by s, the gradient maximum falls by R = G(s) / G(sqrt(s² + r²)) after a known
  extra blur r; R is inverted through a table computed on a step edge blurred as ``selfmodel.corrupt.noise`` does.
  The robot's links are thin bars, not steps: their two edges interfere and the step model reads them as
  sharper than they are (≈ 0.7 × σ at σ = 3). A monotone calibration measured on simulated arm renders
  (:func:`blur_calibration`) maps the step-model value back to σ.
"""

from __future__ import annotations

import functools

import torch
import torch.nn.functional as F
from kornia.filters import spatial_gradient

from selfmodel.base.checks import check_image
from selfmodel.corrupt.noise import default_kernel_size, gaussian_blur, gaussian_kernel1d
from selfmodel.denoise.median import median_filter

_MAD = 0.6744897501960817
_MIN_BLOCKS = 64


def _masked_median(v: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    return torch.nanmedian(torch.where(valid, v, torch.full_like(v, float("nan"))), dim=1).values


def estimate_noise_sigma(x: torch.Tensor) -> torch.Tensor:
    """Gaussian noise standard deviation of each image, in 0–255 units.

    Args:
        x: (B, C, H, W) in [0, 1] (H, W >= 4).

    Returns:
        (B,) float tensor (no gradient).
    """
    check_image(x)
    x = x.detach().float()
    B, C, H, W = x.shape
    x = x[..., : H // 2 * 2, : W // 2 * 2]
    a, b = x[..., 0::2, 0::2], x[..., 0::2, 1::2]
    c, d = x[..., 1::2, 0::2], x[..., 1::2, 1::2]
    hh = ((a - b - c + d) / 2).abs().reshape(B, -1)
    mean = ((a + b + c + d) / 4).reshape(B, -1)
    blocks = torch.stack([a, b, c, d]).reshape(4, B, -1)
    unclipped = ((blocks > 0) & (blocks < 1)).all(dim=0)
    enough = unclipped.sum(dim=1) >= _MIN_BLOCKS
    sigma0 = torch.where(
        enough, _masked_median(hh, unclipped), _masked_median(hh, torch.ones_like(unclipped))
    )
    sigma0 = sigma0.nan_to_num(0.0) / _MAD
    # Unclipped blocks within ~2σ of a bound are still a biased draw (the clipped ones are missing): keep the
    # blocks whose mean is far from both bounds. Where none are (white background, black robot), the unclipped
    # blocks sit on a bound and are half-normal, whose HH spread is sqrt(1 - 2/π) ≈ 0.6 of σ.
    sigma, ok = sigma0, torch.zeros_like(enough)
    for _ in range(2):
        margin = (2.0 * sigma)[:, None]
        far = unclipped & (mean > margin) & (mean < 1 - margin)
        ok = far.sum(dim=1) >= _MIN_BLOCKS
        refined = _masked_median(hh, far).nan_to_num(0.0) / _MAD
        sigma = torch.where(ok, refined, torch.where(enough, sigma0 / 0.6, sigma0))
    # Additive noise leaves almost no 2×2 block perfectly flat (only wholly clipped ones, 1/16 on white); a
    # clean or blurred render on a uniform background is mostly flat: its few unclipped blocks are edges.
    flat = ((blocks == blocks[:1]).all(dim=0)).float().mean(dim=1) > 0.5
    return torch.where(flat, torch.zeros_like(sigma), sigma) * 255.0


def impulse_fraction(x: torch.Tensor, threshold: float = 0.3) -> torch.Tensor:
    """Estimated salt-and-pepper density p of each image.

    A pixel is an impulse when all its channels are exactly 0 (pepper) or exactly 1 (salt) and its grey value
    differs from the 3×3 median of the grey image by more than ``threshold``. Pepper is invisible on black and
    salt on white, so the count is divided by half the area where each kind would show.

    Args:
        x: (B, C, H, W) in [0, 1].

    Returns:
        (B,) float tensor in [0, 1] (no gradient).
    """
    check_image(x)
    x = x.detach().float()
    grey = x.mean(dim=1, keepdim=True)
    med = median_filter(grey, 3)
    pepper = (x == 0).all(dim=1, keepdim=True) & (med - grey > threshold)
    salt = (x == 1).all(dim=1, keepdim=True) & (grey - med > threshold)
    n = (pepper | salt).flatten(1).sum(dim=1).float()
    visible = 0.5 * ((med > threshold).flatten(1).sum(1) + (med < 1 - threshold).flatten(1).sum(1)).float()
    return (n / visible.clamp_min(1.0)).clamp(0.0, 1.0)


def _gradient_magnitude(g: torch.Tensor) -> torch.Tensor:
    """Central-difference gradient magnitude, replicate border: kornia's ``spatial_gradient(mode="diff")``."""
    d = spatial_gradient(g, mode="diff", order=1)
    return torch.sqrt(d[:, :, 0] ** 2 + d[:, :, 1] ** 2)


_REBLUR = 1.5
_SIGMA_GRID = torch.linspace(0.0, 6.0, 121)


@functools.lru_cache(maxsize=1)
def _ratio_table() -> tuple[torch.Tensor, torch.Tensor]:
    """R(s) = max gradient of a step blurred by s / after a further blur by r, for s on the grid.

    A vertical step edge blurred as :func:`selfmodel.corrupt.noise.gaussian_blur` does (separable, reflect border):
    every row is the same 1-D profile, so the whole grid is one batched 1-D convolution (kernels zero-padded
    to the largest, which changes no output) instead of hundreds of small 2-D ones."""
    n = 64
    sig = _SIGMA_GRID.double()
    half = default_kernel_size(float(sig.max())) // 2
    i = torch.arange(-half, half + 1, dtype=torch.float64)
    own = torch.tensor([default_kernel_size(float(v)) // 2 for v in sig], dtype=torch.float64)
    taps = torch.exp(-(i[None] ** 2) / (2 * sig.clamp_min(1e-6)[:, None] ** 2)) * (i.abs()[None] <= own[:, None])
    taps = torch.where(sig[:, None] > 0, taps, (i == 0).double()[None].expand_as(taps))
    taps = taps / taps.sum(dim=1, keepdim=True)
    reblur = gaussian_kernel1d(_REBLUR, default_kernel_size(_REBLUR), torch.float64)
    ratios = torch.zeros_like(sig)
    for off in (0.0, 0.5):  # an edge on a pixel boundary and one through a pixel centre (anti-aliased)
        e = torch.zeros(n, dtype=torch.float64)
        e[n // 2 :] = 1.0
        if off:
            e[n // 2] = off
        e = F.pad(e.view(1, 1, n), (half, half), mode="reflect")
        b1 = F.conv1d(e, taps.view(len(sig), 1, -1)).view(len(sig), 1, n)
        r = len(reblur) // 2
        b2 = F.conv1d(F.pad(b1, (r, r), mode="reflect"), reblur.view(1, 1, -1))

        def grad_max(b: torch.Tensor) -> torch.Tensor:
            bp = F.pad(b, (1, 1), mode="replicate")
            return ((bp[..., 2:] - bp[..., :-2]) / 2).abs().amax(dim=-1).flatten()

        ratios += grad_max(b1) / grad_max(b2) / 2
    return _SIGMA_GRID.clone(), ratios.float()


def _invert_ratio(r: torch.Tensor) -> torch.Tensor:
    grid, table = _ratio_table()  # table decreases with sigma
    t = table.flip(0).to(r.device)
    g = grid.flip(0).to(r.device)
    r = r.clamp(float(t[0]), float(t[-1]))
    idx = torch.searchsorted(t, r).clamp(1, len(t) - 1)
    lo, hi = t[idx - 1], t[idx]
    w = ((r - lo) / (hi - lo).clamp_min(1e-12)).clamp(0, 1)
    return g[idx - 1] + w * (g[idx] - g[idx - 1])


#: Step-model estimate (median over renders) → true σ, from :func:`blur_calibration` on 48 white and 48 cluttered
#: renders of the simulated arm at 100×100 (pose seeds 7 and 8, not the benchmark's), 8-bit quantised:
#: ``python bench/denoise.py --calibrate-blur``. Below 0.15 (the floor a sharp image reads) nothing changes.
BLUR_CALIBRATION: tuple[tuple[float, ...], tuple[float, ...]] = (
    (0.0, 0.15, 0.423, 0.725, 1.210, 1.577, 1.856, 2.161, 2.459, 2.731),
    (0.0, 0.15, 0.75, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0),
)


def _calibrate(raw: torch.Tensor) -> torch.Tensor:
    """Piecewise-linear through :data:`BLUR_CALIBRATION`, extended beyond its end with the last slope."""
    r = torch.tensor(BLUR_CALIBRATION[0], dtype=raw.dtype, device=raw.device)
    t = torch.tensor(BLUR_CALIBRATION[1], dtype=raw.dtype, device=raw.device)
    idx = torch.searchsorted(r, raw.contiguous()).clamp(1, len(r) - 1)
    lo, hi = r[idx - 1], r[idx]
    return t[idx - 1] + (raw - lo) * (t[idx] - t[idx - 1]) / (hi - lo)


def blur_calibration(clean: torch.Tensor, sigmas: tuple[float, ...], **kw) -> torch.Tensor:
    """Median uncalibrated :func:`estimate_blur_sigma` of ``clean`` (N, C, H, W) blurred by each σ, quantised to
    8 bits like a camera; returns (len(sigmas),). The pairs (result, sigmas) are :data:`BLUR_CALIBRATION`."""
    check_image(clean)
    out = []
    for s in sigmas:
        y = (gaussian_blur(clean, float(s)) * 255).round() / 255 if s > 0 else clean
        out.append(estimate_blur_sigma(y, calibrated=False, **kw).median())
    return torch.stack(out)


@functools.lru_cache(maxsize=8)
def _blur_matrix(n: int, sigma: float, dtype: torch.dtype) -> torch.Tensor:
    """(n, n) matrix of :func:`selfmodel.corrupt.noise.gaussian_blur` along one axis (its taps, reflect border
    folded in): blurring a batch is then two matrix products, much faster than a one-channel conv2d."""
    k = default_kernel_size(sigma)
    half = k // 2
    if half >= n:
        raise ValueError(f"kernel_size {k} too large for an image side of {n}")
    g = gaussian_kernel1d(sigma, k, torch.float64)
    m = torch.zeros(n, n, dtype=torch.float64)
    rows = torch.arange(n)
    for t in range(-half, half + 1):
        src = rows + t
        src = torch.where(src < 0, -src, src)
        src = torch.where(src > n - 1, 2 * (n - 1) - src, src)  # reflect (OpenCV's BORDER_REFLECT_101)
        m.index_put_((rows, src), g[t + half].expand(n), accumulate=True)
    return m.to(dtype)


def _max3(g: torch.Tensor) -> torch.Tensor:
    """3×3 maximum (stride 1, borders see only the image), as ``F.max_pool2d(g, 3, 1, 1)``, separably."""
    m = g.clone()
    m[..., :, 1:] = torch.maximum(m[..., :, 1:], g[..., :, :-1])
    m[..., :, :-1] = torch.maximum(m[..., :, :-1], g[..., :, 1:])
    r = m.clone()
    r[..., 1:, :] = torch.maximum(r[..., 1:, :], m[..., :-1, :])
    r[..., :-1, :] = torch.maximum(r[..., :-1, :], m[..., 1:, :])
    return r


def _row_quantile(v: torch.Tensor, valid: torch.Tensor, q: float) -> torch.Tensor:
    """``torch.quantile(v[b][valid[b]], q)`` (linear interpolation) for every row b of (B, N) at once, from the
    top-k of each row (only the largest ~(1 - q) of the valid values are ever looked at). NaN where a row has no
    valid value."""
    B, N = v.shape
    n = valid.sum(dim=1)
    pos = q * (n - 1).clamp_min(0).to(torch.float64)
    lo = pos.floor().long()
    hi = torch.minimum(lo + 1, (n - 1).clamp_min(0))
    k = int((n - lo).max()) if B else 0
    if k == 0:
        return torch.full((B,), float("nan"), dtype=v.dtype, device=v.device)
    top = torch.where(valid, v, torch.full_like(v, -float("inf"))).topk(min(k, N), dim=1).values  # descending
    # ascending index i is descending index n - 1 - i
    i_lo = (n - 1 - lo).clamp(0, top.shape[1] - 1)
    i_hi = (n - 1 - hi).clamp(0, top.shape[1] - 1)
    a, b = top.gather(1, i_lo[:, None])[:, 0], top.gather(1, i_hi[:, None])[:, 0]
    out = a + (b - a) * (pos - lo).to(v.dtype)
    return torch.where(n > 0, out, torch.full_like(out, float("nan")))


def estimate_blur_sigma(
    x: torch.Tensor, quantile: float = 0.3, min_contrast: float = 0.15, calibrated: bool = True
) -> torch.Tensor:
    """Gaussian blur σ of each image in pixels (0 for a sharp image), from its strongest edges.

    Edge points are 3×3 maxima of the grey gradient magnitude above ``min_contrast`` × its maximum over the
    image's strong edges; each gives a σ through the re-blur ratio, and the ``quantile``-th of those is kept
    (the sharpest edges bound the camera blur; smooth texture in clutter only ever looks blurrier). The whole
    batch is done at once: the re-blur is two matrix products, the quantiles come from each image's top-k.

    Args:
        x: (B, C, H, W) in [0, 1], noise-free or nearly (noise makes edges look sharp).
        calibrated: map the step-edge value through :data:`BLUR_CALIBRATION` (the arm's thin links).

    Returns:
        (B,) float tensor (no gradient); 0 where the image has no edges.
    """
    check_image(x)
    x = x.detach().float()
    B, _, H, W = x.shape
    grey = x.mean(dim=1, keepdim=True)
    g1 = _gradient_magnitude(grey)
    bh, bw = (_blur_matrix(n, _REBLUR, grey.dtype).to(grey.device) for n in (H, W))
    blurred = bh @ grey @ bw.T
    g2 = _gradient_magnitude(blurred)
    peak = g1 == _max3(g1)
    flat = g1.flatten(1)
    top = _row_quantile(flat, torch.ones_like(flat, dtype=torch.bool), 0.995).view(-1, 1, 1, 1)
    edges = peak & (g1 > (min_contrast * top).clamp_min(0.02))
    edges[..., :3, :] = False
    edges[..., -3:, :] = False
    edges[..., :, :3] = False
    edges[..., :, -3:] = False
    ratio = (g1 / g2.clamp_min(1e-6)).flatten(1)
    r = _row_quantile(ratio, edges.flatten(1), 1.0 - quantile)
    raw = torch.where(torch.isnan(r), torch.zeros_like(r), _invert_ratio(r.nan_to_num(1.0)))
    return _calibrate(raw) if calibrated else raw

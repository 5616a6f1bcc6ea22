"""Per-pixel neighbourhood features for the IFT-SVM-guided filters.

Everything works on (B, C, H, W) tensors in [0, 1] and returns (B, F, H, W) feature maps (one row per pixel
once flattened with :func:`flatten_features`). Window statistics use reflect padding so borders look like
interiors; the box mean and the Sobel filter are kornia's (``box_blur``, ``filter2d`` with the kernel of
``get_spatial_gradient_kernel2d``), with that border (kornia's ``spatial_gradient`` pads by replicating, which
would move the border features the shipped classifiers were fitted on). Noise levels ``sigma`` are in [0, 1]
units here, as tensors of shape (B,) (the modules convert from 0–255).
"""

from __future__ import annotations

import torch
from kornia.filters import box_blur, filter2d, get_spatial_gradient_kernel2d

from selfmodel.base.checks import check_odd
from selfmodel.denoise.median import median_filter

#: Names of the guided-NLM features, in channel order of :func:`nlm_features`.
NLM_FEATURES = (
    "std_low",
    "std_high",
    "grad_high",
    "method_noise_std_high",
    "method_noise_std_low",
    "abs_diff",
    "sure_diff",
    "intensity",
)
#: Names of the impulse-detector features, in channel order of :func:`impulse_features`.
IMPULSE_FEATURES = (
    "dev_median3",
    "dev_median5",
    "prediction_error",
    "local_std",
    "extremeness",
    "extreme_share",
    "channel_spread",
)


def box_filter(x: torch.Tensor, size: int) -> torch.Tensor:
    """Mean over a size×size window (odd size), reflect border: (B, C, H, W) -> same (kornia's ``box_blur``).

    Example:
        >>> float(box_filter(torch.ones(1, 1, 8, 8), 3).mean())
        1.0
    """
    size = check_odd("window size", size)
    return box_blur(x, (size, size), border_type="reflect")


def local_std(x: torch.Tensor, size: int) -> torch.Tensor:
    """Standard deviation over a size×size window: (B, C, H, W) -> same."""
    m = box_filter(x, size)
    return (box_filter(x * x, size) - m * m).clamp_min(0.0).add(1e-12).sqrt()


def gradient_magnitude(x: torch.Tensor) -> torch.Tensor:
    """Sobel gradient magnitude (kernels / 8, reflect border), (B, C, H, W) -> same (per channel)."""
    k = get_spatial_gradient_kernel2d("sobel", 1).to(dtype=x.dtype, device=x.device) / 8
    gx = filter2d(x, k[0:1], border_type="reflect")
    gy = filter2d(x, k[1:2], border_type="reflect")
    return (gx * gx + gy * gy).add(1e-12).sqrt()


def grey(x: torch.Tensor) -> torch.Tensor:
    """Channel mean (B, C, H, W) -> (B, 1, H, W)."""
    return x.mean(dim=1, keepdim=True)


def sure_map(
    y: torch.Tensor,
    f: torch.Tensor,
    f_perturbed: torch.Tensor,
    probe: torch.Tensor,
    eps: torch.Tensor,
    sigma: torch.Tensor,
    window: int,
) -> torch.Tensor:
    """Windowed Monte-Carlo SURE of a denoiser's output, per pixel (Ramani, Blu & Unser 2008).

    SURE = ‖y − f(y)‖² − σ² + 2σ² div f, with div f ≈ probe · (f(y + ε·probe) − f(y)) / ε, averaged over the
    channels and a window×window neighbourhood. y, f, f_perturbed, probe: (B, C, H, W); eps, sigma: (B,).
    Returns (B, 1, H, W): an unbiased estimate of the local mean squared error (before clipping effects).
    """
    s2 = (sigma * sigma).view(-1, 1, 1, 1)
    div = probe * (f_perturbed - f) / eps.view(-1, 1, 1, 1)
    per_pixel = (y - f) ** 2 - s2 + 2.0 * s2 * div
    return box_filter(per_pixel.mean(dim=1, keepdim=True), window)


def nlm_features(
    y: torch.Tensor,
    low: torch.Tensor,
    high: torch.Tensor,
    sure_low: torch.Tensor,
    sure_high: torch.Tensor,
    sigma: torch.Tensor,
    window: int = 5,
) -> torch.Tensor:
    """Features deciding between a weak (``low``) and a strong (``high``) NLM output, per pixel.

    Args:
        y: noisy image (B, C, H, W) in [0, 1]; low, high: the two NLM outputs, same shape.
        sure_low, sure_high: windowed SURE maps (B, 1, H, W) of the two outputs (:func:`sure_map`).
        sigma: (B,) noise std in [0, 1] units; scale-like features are divided by it (σ² for SURE) so that one
            model serves several noise levels.
        window: side of the local-statistics window (odd).

    Returns:
        (B, len(NLM_FEATURES), H, W) in the order of ``NLM_FEATURES``.
    """
    s = sigma.view(-1, 1, 1, 1).clamp_min(1e-4)
    gy, gl, gh = grey(y), grey(low), grey(high)
    feats = [
        local_std(gl, window) / s,
        local_std(gh, window) / s,
        gradient_magnitude(gh) / s,
        local_std(gy - gh, window) / s,
        local_std(gy - gl, window) / s,
        box_filter((low - high).abs().mean(dim=1, keepdim=True), window) / s,
        (sure_low - sure_high) / (s * s),
        gh,
    ]
    return torch.cat(feats, dim=1)


def impulse_features(x: torch.Tensor) -> torch.Tensor:
    """Features telling salt-and-pepper impulses from image pixels, per pixel (shared by the channels).

    Args:
        x: (B, C, H, W) in [0, 1].

    Returns:
        (B, len(IMPULSE_FEATURES), H, W) in the order of ``IMPULSE_FEATURES``: deviation from the 3×3 and 5×5
        medians, error of predicting the pixel by the mean of its 8 neighbours, 3×3 local std, distance of the
        pixel from the nearest extreme (0 or 1), share of near-extreme pixels in the 5×5 window, and the
        spread of the channels (an impulse sets every channel to the same value).
    """
    g = grey(x)
    neighbours = (box_filter(g, 3) * 9 - g) / 8
    ext = torch.minimum(x.amin(dim=1, keepdim=True), 1 - x.amax(dim=1, keepdim=True))
    near_extreme = torch.sigmoid((0.02 - ext) * 200.0)
    feats = [
        (g - median_filter(g, 3)).abs(),
        (g - median_filter(g, 5)).abs(),
        (g - neighbours).abs(),
        local_std(g, 3),
        ext,
        box_filter(near_extreme, 5),
        x.amax(dim=1, keepdim=True) - x.amin(dim=1, keepdim=True),
    ]
    return torch.cat(feats, dim=1)


def flatten_features(f: torch.Tensor) -> torch.Tensor:
    """(B, F, H, W) feature maps -> (B·H·W, F) rows, pixel order b, h, w."""
    return f.permute(0, 2, 3, 1).reshape(-1, f.shape[1])

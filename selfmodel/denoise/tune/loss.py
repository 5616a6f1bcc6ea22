"""Task-aware tuning: fit a denoiser's parameters (Wiener K, NLM h, median blend, …) by gradient so that what
the self-model needs survives, the robot's silhouette under FFKSM's colour threshold, not only pixel error.

The hard threshold ``max_c x < t`` has no gradient, so the loss uses its soft form
``sigmoid((t - max_c x) / τ)`` against the ground-truth mask, with binary cross-entropy weighted up near the
mask boundary, a soft Dice term, and a small pixel MSE that keeps the image itself plausible.

This sits above the filters (it imports the colour segmenter); the file it fills is
:mod:`selfmodel.denoise.tuned_file`, the command that runs it :mod:`selfmodel.denoise.tune.command`.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from kornia.morphology import dilation
from torch import nn

from selfmodel.denoise.tuned_file import TuneResult, tunable_parameters
from selfmodel.metrics.image import mask_boundary
from selfmodel.segment.color import soft_color_threshold_mask


def soft_colour_mask(x: torch.Tensor, threshold: float = 0.35, tau: float = 0.03) -> torch.Tensor:
    """Differentiable colour-threshold mask: (B, 3, H, W) in [0, 1] → (B, 1, H, W) in (0, 1).

    The same soft threshold the self-model's end-to-end training uses (``segment.temperature``).
    """
    if not 0.0 < threshold < 1.0:
        raise ValueError(f"threshold must be in (0, 1), got {threshold}")
    return soft_color_threshold_mask(x, threshold, tau)


def boundary_weights(mask: torch.Tensor, width: int = 2, weight: float = 4.0) -> torch.Tensor:
    """1 plus ``weight`` within ``width`` px of the (B, 1, H, W) mask's boundary (inside or out)."""
    b = mask_boundary(mask).float()
    if width <= 0:
        return 1.0 + weight * b
    square = torch.ones(2 * width + 1, 2 * width + 1, dtype=b.dtype, device=b.device)
    return 1.0 + weight * dilation(b, square, border_type="constant", border_value=0.0)  # kornia: = max_pool2d


def morphology_loss(
    denoised: torch.Tensor,
    clean: torch.Tensor,
    gt_mask: torch.Tensor,
    threshold: float = 0.35,
    tau: float = 0.03,
    pixel_weight: float = 0.1,
) -> torch.Tensor:
    """Boundary-weighted BCE + soft Dice of the soft colour mask + ``pixel_weight`` × pixel MSE (scalar)."""
    soft = soft_colour_mask(denoised, threshold, tau).clamp(1e-6, 1 - 1e-6)
    target = (gt_mask > 0.5).to(soft.dtype)
    w = boundary_weights(target)
    bce = (F.binary_cross_entropy(soft, target, reduction="none") * w).sum() / w.sum()
    dice = 1 - (2 * (soft * target).sum() + 1) / (soft.sum() + target.sum() + 1)
    return bce + dice + pixel_weight * F.mse_loss(denoised, clean)


def _evaluate(denoiser, noisy, clean, mask, batch_size, kw) -> float:
    with torch.no_grad():
        losses = [
            float(
                morphology_loss(
                    denoiser(noisy[i : i + batch_size]),
                    clean[i : i + batch_size],
                    mask[i : i + batch_size],
                    **kw,
                )
            )
            * len(noisy[i : i + batch_size])
            for i in range(0, len(noisy), batch_size)
        ]
    return sum(losses) / len(noisy)


def tune_denoiser(
    denoiser: nn.Module,
    noisy: torch.Tensor,
    clean: torch.Tensor,
    gt_mask: torch.Tensor,
    steps: int = 50,
    lr: float = 0.05,
    batch_size: int = 8,
    generator: torch.Generator | None = None,
    threshold: float = 0.35,
    tau: float = 0.03,
    pixel_weight: float = 0.1,
) -> TuneResult:
    """Fit ``denoiser``'s parameters in place with Adam on :func:`morphology_loss`.

    Args:
        denoiser: a module ``forward(x) -> x'`` with at least one parameter that requires grad.
        noisy, clean: (N, 3, H, W) corrupted images and their clean versions, in [0, 1].
        gt_mask: (N, 1, H, W) ground-truth robot masks.
        steps, lr, batch_size: optimisation; each step draws a random minibatch from ``generator``.

    Returns:
        :class:`TuneResult` (the loss before/after is over all N images).
    """
    if (
        noisy.shape != clean.shape
        or noisy.ndim != 4
        or gt_mask.shape != (noisy.shape[0], 1, *noisy.shape[2:])
    ):
        raise ValueError(
            f"expected noisy/clean (N, 3, H, W) and gt_mask (N, 1, H, W), got {tuple(noisy.shape)}, "
            f"{tuple(clean.shape)}, {tuple(gt_mask.shape)}"
        )
    if steps < 1 or batch_size < 1 or not lr > 0:
        raise ValueError(f"steps and batch_size must be >= 1 and lr > 0, got {steps}, {batch_size}, {lr}")
    kw = {"threshold": threshold, "tau": tau, "pixel_weight": pixel_weight}
    params = tunable_parameters(denoiser)
    before = _evaluate(denoiser, noisy, clean, gt_mask, batch_size, kw)
    opt = torch.optim.Adam(params.values(), lr=lr)
    history = []
    for _ in range(steps):
        idx = torch.randperm(noisy.shape[0], generator=generator)[:batch_size]
        loss = morphology_loss(denoiser(noisy[idx]), clean[idx], gt_mask[idx], **kw)
        opt.zero_grad()
        loss.backward()
        opt.step()
        history.append(float(loss.detach()))
    after = _evaluate(denoiser, noisy, clean, gt_mask, batch_size, kw)
    state = {n: p.detach().clone() for n, p in params.items()}
    return TuneResult(state, before, after, history)

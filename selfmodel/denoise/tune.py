"""Task-aware tuning: fit a denoiser's parameters (Wiener K, NLM h, median blend, …) by gradient so that what
the self-model needs survives, the robot's silhouette under FFKSM's colour threshold, not only pixel error.

The hard threshold ``max_c x < t`` has no gradient, so the loss uses its soft form
``sigmoid((t - max_c x) / τ)`` against the ground-truth mask, with binary cross-entropy weighted up near the
mask boundary, a soft Dice term, and a small pixel MSE that keeps the image itself plausible.

The command (``python -m selfmodel.denoise.tune denoise=nlm noise=gauss ...``, :mod:`selfmodel.denoise.tune_cli`)
fits a configured filter on simulated frames and writes a file that ``denoise.tuned_path=PATH`` loads.
"""

from __future__ import annotations

import io
import os
from dataclasses import dataclass, field

import torch
import torch.nn.functional as F
from torch import nn

from selfmodel.atomic import atomic_write_bytes
from selfmodel.checkpoints import nested_differences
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
    near = F.max_pool2d(b, 2 * width + 1, stride=1, padding=width) if width > 0 else b
    return 1.0 + weight * near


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


@dataclass
class TuneResult:
    """Fitted parameters (``state``: the tunable tensors by name) and the loss before, per step and after."""

    state: dict[str, torch.Tensor]
    loss_before: float
    loss_after: float
    history: list[float] = field(default_factory=list)


def tunable_parameters(denoiser: nn.Module) -> dict[str, nn.Parameter]:
    params = {n: p for n, p in denoiser.named_parameters() if p.requires_grad}
    if not params:
        raise ValueError(f"{type(denoiser).__name__} has no tunable parameters")
    return params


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


def _class_name(denoiser: nn.Module) -> str:
    return f"{type(denoiser).__module__}.{type(denoiser).__qualname__}"


#: Fixed (untuned) settings a tuned parameter depends on: an NLM h tuned with one search window does not carry
#: over to another, so a file records them and loading into a filter with other settings is refused.
STRUCTURAL_SETTINGS = ("patch_size", "search_size", "kernel_size")


def structural_settings(denoiser: nn.Module) -> dict[str, dict[str, int]]:
    """{submodule name ("" for the filter itself): {setting: value}} of :data:`STRUCTURAL_SETTINGS`."""
    out = {}
    for name, module in denoiser.named_modules():
        found = {k: int(getattr(module, k)) for k in STRUCTURAL_SETTINGS if isinstance(getattr(module, k, None), int)}
        if found:
            out[name] = found
    return out


def save_tuned(
    path: str | os.PathLike, denoiser: nn.Module, result: TuneResult | None = None, meta: dict | None = None
) -> None:
    """Write the denoiser's tunable parameters (and the tuning losses) atomically with ``torch.save``.

    ``meta`` (plain str/int/float/bool/list/dict values) is stored beside them, e.g. what the command was
    run with and the scores it measured; ``meta["denoise"]`` names the filter in error messages."""
    payload = {
        "class": _class_name(denoiser),
        "state": {n: p.detach().cpu().clone() for n, p in tunable_parameters(denoiser).items()},
        "settings": structural_settings(denoiser),
        "meta": dict(meta or {}),
    }
    if result is not None:
        payload.update(loss_before=result.loss_before, loss_after=result.loss_after, history=result.history)
    buf = io.BytesIO()
    torch.save(payload, buf)
    atomic_write_bytes(path, buf.getvalue())


def read_tuned(path: str | os.PathLike) -> dict:
    """The payload :func:`save_tuned` wrote: ``class``, ``state``, ``meta`` and the losses."""
    if not os.path.isfile(path):
        raise FileNotFoundError(f"no tuned denoiser parameters at {path}")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # noqa: BLE001 - any unpickling failure means the same thing to the user
        raise ValueError(f"{path} is not a tuned-parameters file ({type(err).__name__})") from err
    if not isinstance(payload, dict) or "class" not in payload or "state" not in payload:
        raise ValueError(f"{path} is not a tuned-parameters file (written by python -m selfmodel.denoise.tune)")
    return payload


def load_tuned(path: str | os.PathLike, denoiser: nn.Module) -> nn.Module:
    """Load parameters written by :func:`save_tuned` into ``denoiser`` (same class, same parameters); returns it.

    Raises FileNotFoundError for a missing file and ValueError for a file of another filter, or of the same
    filter with other :data:`STRUCTURAL_SETTINGS` (e.g. an NLM search window)."""
    payload = read_tuned(path)
    cls = _class_name(denoiser)
    if payload["class"] != cls:
        name = payload.get("meta", {}).get("denoise")
        what = f"denoise={name} ({payload['class']})" if name else payload["class"]
        raise ValueError(f"{path} holds parameters of {what}, not of {cls}")
    params = tunable_parameters(denoiser)
    if set(params) != set(payload["state"]):
        raise ValueError(
            f"{path} holds parameters {sorted(payload['state'])} of {cls}, this one has {sorted(params)} "
            "(e.g. a blind and a known-sigma Wiener differ)"
        )
    saved = payload.get("settings")  # absent in files written before it was recorded
    diff = nested_differences(saved, structural_settings(denoiser)) if saved is not None else {}
    if diff:
        listed = ", ".join(f"{k} {a} in the file, {b} here" for k, (a, b) in diff.items())
        raise ValueError(f"{path} was tuned with other filter settings ({listed}); re-tune, or set them back")
    with torch.no_grad():
        for n, p in params.items():
            v = payload["state"][n]
            if v.shape != p.shape:
                raise ValueError(f"{path}: parameter {n} has shape {tuple(v.shape)}, expected {tuple(p.shape)}")
            p.copy_(v)
    return denoiser


if __name__ == "__main__":
    import sys

    from selfmodel.denoise.tune_cli import main

    sys.exit(main())

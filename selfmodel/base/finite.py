"""Guards against non-finite numbers: a NaN or an infinity stops the run where it appears, never downstream.

A NaN is silent in PyTorch: a NaN loss trains a NaN network, a NaN image thresholds to an empty mask, and a
score of NaN images against clean ones can even look perfect. Three guards make that impossible:

- :func:`check_finite` raises :class:`NonFiniteError`, naming the pipeline stage (``corruption``,
  ``denoiser``, ``segmenter``, ...) whose output first holds a non-finite value;
  :func:`guard_stage` attaches that check to a module's output (a forward hook), so every call site of the
  stage is covered, including ones added later;
- :class:`selfmodel.training.callbacks.FiniteGuard`, a Lightning callback (in the training-side module, so that scoring
  does not import Lightning), stops training at the first non-finite loss (before the optimiser step uses it)
  or parameter (after the step), with one line naming the step and the likely cause; it raises before any
  checkpoint of that step is written, so ``last.ckpt`` keeps the last finite weights, and the runner writes no
  ``metrics.json``;
- :func:`check_finite_state` refuses a checkpoint whose weights are not finite (one saved without these guards).

Every error here is a ``ValueError`` subclass, so the entry points report it as one line with exit code 2.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch


class NonFiniteError(ValueError):
    """A value that must be finite is NaN or infinite."""


def describe_non_finite(x: torch.Tensor) -> str:
    """How many values of ``x`` are NaN and infinite, in words (for an error message)."""
    nan = int(torch.isnan(x).sum())
    inf = int(torch.isinf(x).sum())
    parts = [f"{nan} NaN" if nan else "", f"{inf} infinite" if inf else ""]
    return " and ".join(p for p in parts if p) + f" of {x.numel()} values"


def _tensors(value: Any):
    """The floating tensors inside ``value`` (a tensor, a tuple/list/dict of them, a NamedTuple)."""
    if isinstance(value, torch.Tensor):
        if value.is_floating_point() or value.is_complex():
            yield value
    elif isinstance(value, Mapping):
        for v in value.values():
            yield from _tensors(v)
    elif isinstance(value, (tuple, list)):
        for v in value:
            yield from _tensors(v)


def all_finite(t: torch.Tensor) -> bool:
    """Whether every value of ``t`` is finite. A sum of finite values is finite unless it overflows, and one
    reduction is ~8x faster than ``isfinite(t).all()`` (this runs per sample in every data module), so only a
    non-finite sum needs the exact test.

    Example:
        >>> all_finite(torch.ones(3)), all_finite(torch.tensor([1.0, float("nan")]))
        (True, False)
    """
    return bool(torch.isfinite(t.sum())) or bool(torch.isfinite(t).all())


def check_finite(stage: str, value: Any, hint: str = "") -> Any:
    """Return ``value`` unchanged, or raise :class:`NonFiniteError` naming ``stage`` when any floating tensor in
    it holds a NaN or an infinity.

    Args:
        stage: what produced ``value``, e.g. ``"denoiser (NLM)"``.
        value: a tensor (any shape), or a tuple / list / dict of tensors.
        hint: appended to the message (what to change).

    Example:
        >>> check_finite("corruption", torch.zeros(1, 3, 4, 4)).shape
        torch.Size([1, 3, 4, 4])
    """
    for t in _tensors(value):
        if not all_finite(t):
            more = f"; {hint}" if hint else ""
            raise NonFiniteError(f"the {stage} stage produced non-finite values ({describe_non_finite(t)}){more}")
    return value


class _FiniteOutput:
    """A forward hook checking a module's output (a top-level class, so modules stay picklable for workers)."""

    def __init__(self, stage: str) -> None:
        self.stage = stage

    def __call__(self, module: torch.nn.Module, args: tuple, output: Any) -> None:
        check_finite(f"{self.stage} ({type(module).__name__})", output, _hint(self.stage, module))


def _hint(stage: str, module: torch.nn.Module) -> str:
    return f"check the {stage}'s settings (e.g. an extreme level or sigma in {type(module).__name__})"


def guard_stage(module: torch.nn.Module | None, stage: str) -> torch.nn.Module | None:
    """Make every call of ``module`` check that its output is finite (raise naming ``stage`` otherwise).

    Idempotent: a module guarded twice is checked once. Returns ``module`` (None passes through).

    Example:
        >>> den = guard_stage(torch.nn.Identity(), "denoiser")
        >>> den(torch.ones(1, 3, 2, 2)).shape
        torch.Size([1, 3, 2, 2])
    """
    if module is None:
        return None
    if not any(isinstance(h, _FiniteOutput) for h in module._forward_hooks.values()):
        module.register_forward_hook(_FiniteOutput(stage))
    return module


def check_finite_state(state: Mapping[str, Any], what: str) -> None:
    """Raise :class:`NonFiniteError` when any tensor of a state dict (a checkpoint's weights) is not finite."""
    bad = [k for k, v in state.items() if isinstance(v, torch.Tensor) and v.is_floating_point()
           and not bool(torch.isfinite(v).all())]
    if bad:
        raise NonFiniteError(
            f"{what} holds non-finite weights ({len(bad)} of {len(state)} tensors, e.g. {bad[0]}): the training "
            "that wrote it diverged; retrain with a lower model.module.lr"
        )

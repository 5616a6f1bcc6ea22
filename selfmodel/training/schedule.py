"""The optimiser and learning-rate schedule both LightningModules use: Adam, decaying exponentially from
``lr`` to ``lr_final`` over the training budget.

Why the budget and not the step count alone: runs here are time-boxed (``trainer.max_time``), and a schedule
tied to steps would end a slow machine's run at a high learning rate. :func:`budget_progress` is the share of
the budget spent, steps against the decay steps or the time against the trainer's time limit, whichever is
further; the time is read from the trainer's :class:`lightning.pytorch.callbacks.Timer` (found by type, through
its public ``time_elapsed`` / ``time_remaining``), which Lightning adds for ``max_time``.

Example:
    >>> import torch
    >>> p = [torch.nn.Parameter(torch.zeros(1))]
    >>> conf = adam_with_budget_decay(p, lr=1e-2, lr_final=1e-4, progress=lambda step: min(1.0, step / 10))
    >>> conf["lr_scheduler"]["interval"]
    'step'
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

import torch
from lightning.pytorch.callbacks import Timer


def budget_timer(trainer: object | None) -> Timer | None:
    """The trainer's first :class:`Timer` callback that has a time limit, or None."""
    callbacks = getattr(trainer, "callbacks", None) or []
    return next((c for c in callbacks if isinstance(c, Timer) and c.time_remaining() is not None), None)


def budget_progress(trainer: object | None, step: int, decay_steps: int | None) -> float:
    """Share of the training budget spent at ``step``, in [0, 1].

    Args:
        trainer: the Lightning trainer (None outside a fit: steps only).
        step: optimiser steps taken.
        decay_steps: steps of the whole budget; None: no step budget (time only, or 0 without a timer).
    Returns:
        max(step / decay_steps, elapsed / time limit), clamped to 1.
    """
    frac = 0.0 if decay_steps is None else step / max(1, int(decay_steps))
    timer = budget_timer(trainer)
    if timer is not None:
        elapsed = timer.time_elapsed()
        if elapsed > 0:
            frac = max(frac, elapsed / (elapsed + max(0.0, float(timer.time_remaining()))))
    return min(1.0, frac)


def adam_with_budget_decay(
    params: Iterable[torch.nn.Parameter],
    lr: float,
    lr_final: float,
    progress: Callable[[int], float],
    weight_decay: float = 0.0,
) -> dict:
    """Lightning's ``configure_optimizers`` answer: Adam at ``lr``, times (lr_final / lr) ** progress(step)
    every step, so the rate reaches ``lr_final`` when ``progress`` reaches 1."""
    if lr <= 0 or lr_final <= 0:
        raise ValueError(f"model.lr and model.lr_final must be > 0, got {lr} and {lr_final}")
    opt = torch.optim.Adam(params, lr=lr, weight_decay=weight_decay)
    ratio = lr_final / lr
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda step: ratio ** progress(step))
    return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "interval": "step"}}

"""The training progress bar: one bar over the run's budget (steps done of ``trainer.max_steps``, and the time
left of ``trainer.max_time``), not over epochs: ``train ━━━━━━━ 1200/4000 steps · 6:12 left train/loss: 0.012``.

The project trains to a step or time budget with ``max_epochs: -1``, where Lightning's own bars count epochs of
an unlimited run (``Epoch 10/-2``). This bar shows what ends the run instead. The time left comes from
Lightning's :class:`~lightning.pytorch.callbacks.Timer` (found by type, read through its public
``time_remaining``).

Example:
    >>> import lightning as L
    >>> trainer = L.Trainer(max_steps=100, callbacks=[BudgetProgressBar()], logger=False)  # doctest: +SKIP
"""

from __future__ import annotations

import lightning as L
from lightning.pytorch.callbacks import ProgressBar, Timer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn


def time_left(trainer: L.Trainer) -> float | None:
    """Seconds left of ``trainer.max_time`` (its :class:`Timer`), or None when the run has no time budget."""
    timer = next((c for c in trainer.callbacks if isinstance(c, Timer)), None)
    remaining = timer.time_remaining() if timer is not None else None
    return None if remaining is None else max(float(remaining), 0.0)


def budget_text(trainer: L.Trainer) -> str:
    """The time left as ``m:ss left`` when the run has a time budget, else ``""`` (the bar shows the steps)."""
    remaining = time_left(trainer)
    if remaining is None:
        return ""
    seconds = int(remaining)
    return f"· {seconds // 60}:{seconds % 60:02d} left"


def _format_metrics(metrics: dict) -> str:
    return "  ".join(f"{k}: {v:.4g}" if isinstance(v, float) else f"{k}: {v}" for k, v in metrics.items())


class BudgetProgressBar(ProgressBar):
    """A rich bar of the training steps against ``trainer.max_steps``, with the budget left and the logged
    progress-bar metrics (``train/loss``, ``val/...``); refreshed every ``refresh_rate`` steps."""

    def __init__(self, refresh_rate: int = 5) -> None:
        super().__init__()
        if refresh_rate < 1:
            raise ValueError(f"callbacks.progress_bar.refresh_rate must be >= 1, got {refresh_rate}")
        self.refresh_rate = refresh_rate
        self._enabled = True
        self._progress: Progress | None = None
        self._task = None

    def disable(self) -> None:
        self._enabled = False

    def enable(self) -> None:
        self._enabled = True

    @property
    def is_enabled(self) -> bool:
        return self._enabled

    def _update(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if self._progress is None:
            return
        metrics = {k: v for k, v in self.get_metrics(trainer, pl_module).items() if k != "v_num"}
        self._progress.update(
            self._task, completed=trainer.global_step, left=budget_text(trainer), metrics=_format_metrics(metrics),
            refresh=True,
        )

    def on_train_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if not self._enabled:
            return
        total = trainer.max_steps if trainer.max_steps is not None and trainer.max_steps > 0 else None
        self._progress = Progress(
            TextColumn("train"),
            BarColumn(bar_width=24),
            MofNCompleteColumn(),
            TextColumn("steps {task.fields[left]}"),
            TextColumn("{task.fields[metrics]}"),
            console=Console(stderr=True),
            transient=False,
            auto_refresh=False,  # no drawing thread beside training: redrawn on each update below
        )
        self._task = self._progress.add_task(
            "train", total=total, completed=trainer.global_step, left=budget_text(trainer), metrics=""
        )
        self._progress.start()

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        if trainer.global_step % self.refresh_rate == 0:
            self._update(trainer, pl_module)

    def on_validation_end(self, trainer, pl_module) -> None:
        if not trainer.sanity_checking:
            self._update(trainer, pl_module)

    def on_train_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self._update(trainer, pl_module)
        self._stop()

    def on_exception(self, trainer, pl_module, exception) -> None:
        self._stop()

    def _stop(self) -> None:
        if self._progress is not None:
            self._progress.stop()
            self._progress = None

"""Lightning callbacks that stand for what a cluster or a user does to a run, given on the command line as
``+callbacks.NAME={_target_: tests.robust.signals.SignalAt, ...}``: a real signal sent to the run's own process
at a chosen hook and step (SIGTERM of a preemption, SIGKILL of ``kill -9``, SIGUSR2 of submitit's timeout, ...),
and a wait for a file at a chosen step (so that a second run can be started while the first one holds its
folder)."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import lightning as L

HOOKS = ("train_batch_start", "train_batch_end", "validation_start", "validation_batch_end", "validation_end",
         "save_checkpoint")


class SignalAt(L.Callback):
    """Send ``signum`` (a number or a name: ``SIGTERM``) to this process at ``hook`` when the trainer's global step
    is ``step``. With ``once`` (a file), only when that file does not exist yet (it is created first), so the
    run that resumes is not signalled again."""

    def __init__(self, signum: int | str = "SIGTERM", step: int = 3, hook: str = "train_batch_end",
                 once: str | None = None) -> None:
        if hook not in HOOKS:
            raise ValueError(f"hook must be one of {', '.join(HOOKS)}, got {hook!r}")
        self.signum = signal.Signals[signum] if isinstance(signum, str) else signal.Signals(signum)
        self.step, self.hook, self.once = int(step), hook, once

    def _maybe(self, trainer: L.Trainer, hook: str) -> None:
        if hook != self.hook or trainer.global_step != self.step or trainer.sanity_checking:
            return
        if self.once is not None:
            marker = Path(self.once)
            if marker.exists():
                return
            marker.write_text(f"{self.signum.name} at {hook}, step {self.step}\n")
        os.kill(os.getpid(), self.signum)
        time.sleep(0.05)  # the handler runs at the next bytecode; give a default action time to act

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx) -> None:
        self._maybe(trainer, "train_batch_start")

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        self._maybe(trainer, "train_batch_end")

    def on_validation_start(self, trainer, pl_module) -> None:
        self._maybe(trainer, "validation_start")

    def on_validation_batch_end(self, trainer, pl_module, outputs, batch, batch_idx, dataloader_idx=0) -> None:
        self._maybe(trainer, "validation_batch_end")

    def on_validation_end(self, trainer, pl_module) -> None:
        self._maybe(trainer, "validation_end")

    def on_save_checkpoint(self, trainer, pl_module, checkpoint) -> None:
        self._maybe(trainer, "save_checkpoint")


class WaitFor(L.Callback):
    """At the start of training step ``step``, wait until the file ``path`` exists (at most ``timeout`` s)."""

    def __init__(self, path: str, step: int = 2, timeout: float = 300.0) -> None:
        self.path, self.step, self.timeout = Path(path), int(step), float(timeout)

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx) -> None:
        deadline = time.time() + self.timeout
        while trainer.global_step == self.step and not self.path.exists() and time.time() < deadline:
            time.sleep(0.05)


def callback(name: str, target: str, **params) -> str:
    """The override that adds callback ``name`` (``+callbacks.NAME={_target_: ..., key: value}``)."""
    body = ", ".join([f"_target_: tests.robust.signals.{target}", *(f"{k}: {v}" for k, v in params.items())])
    return f"+callbacks.{name}={{{body}}}"

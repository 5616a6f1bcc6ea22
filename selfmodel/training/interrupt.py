"""A training stopped by a signal ends as an unfinished run: its checkpoint written, a non-zero exit, resumable.

Why: Lightning turns SIGTERM (what a SLURM cluster sends on preemption or at a time limit) into ``SystemExit``
with no code, so the process would exit 0 with no ``metrics.json`` and a sweep would count it as a success. Here
:class:`StopOnSignal` takes the stop signals for the length of the fit: SIGTERM, SIGINT (Ctrl-C), SIGHUP (the
terminal closed), SIGUSR1 and SIGUSR2 (a cluster's warning before a time limit; SIGUSR2 is submitit's),
SIGXCPU (a CPU-time limit), SIGPWR. A signal is noted by its handler and acted on at the next whole step (the
start of the next training step, or the end of training), never in the middle of one:

1. the checkpoint of that step is written (``last.ckpt``; the loggers are flushed with it), so the run
   resumes from it: the same command again continues where it stopped;
2. if the process had its own handler for that signal before the fit (submitit's, which requeues the job and
   exits with its requeue code), that handler is called now; if it returns, training goes on (the process's
   owner chose so);
3. otherwise the fit ends with :class:`TrainingInterrupted`, which the entry points turn into one line and exit
   code 128 + the signal's number (143 for SIGTERM, as a shell reports a process killed by it).

A signal the process ignores (``nohup`` ignores SIGHUP) stays ignored. When the fit ends, the handlers that were
there before are put back.
"""

from __future__ import annotations

import signal
import threading
from pathlib import Path
from types import FrameType
from typing import Any

import lightning as L

from selfmodel.base.errors import TrainingInterrupted
from selfmodel.training.checkpoint_writing import as_the_step_ended

__all__ = ["STOP_SIGNALS", "StopOnSignal", "TrainingInterrupted"]

STOP_SIGNALS = tuple(getattr(signal, name) for name in ("SIGTERM", "SIGINT", "SIGHUP", "SIGUSR1", "SIGUSR2",
                                                         "SIGXCPU", "SIGPWR") if hasattr(signal, name))


class StopOnSignal(L.Callback):
    """Turn the stop signals into a checkpoint and an unfinished run (see the module docstring).

    Args:
        checkpoint: the file the checkpoint of the step the signal came in is written to (``last.ckpt``).
    """

    def __init__(self, checkpoint: str | Path) -> None:
        self.checkpoint = Path(checkpoint)
        self._before: dict[int, Any] = {}  # the handlers of the process before the fit
        self._replaced: dict[int, Any] = {}  # the handlers replaced at the start of training
        self._pending: int | None = None

    def setup(self, trainer: L.Trainer, pl_module: L.LightningModule, stage: str) -> None:
        # before Lightning puts its own SIGTERM handler in (it would end the process with exit code 0)
        self._before = {s: signal.getsignal(s) for s in STOP_SIGNALS}

    def _note(self, signum: int, frame: FrameType | None) -> None:
        if self._pending is None:
            self._pending = signum

    def on_train_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self._pending = signal.SIGTERM if trainer.received_sigterm else None
        if threading.current_thread() is not threading.main_thread():
            return  # signals reach the main thread only
        for signum in STOP_SIGNALS:
            current = signal.getsignal(signum)
            if current == signal.SIG_IGN or self._before.get(signum) == signal.SIG_IGN:
                continue
            self._replaced[signum] = current
            signal.signal(signum, self._note)

    def _restore(self) -> None:
        for signum, handler in self._replaced.items():
            signal.signal(signum, handler if handler is not None else signal.SIG_DFL)
        self._replaced = {}

    def _act(self, trainer: L.Trainer, at_batch_start: bool) -> None:
        if self._pending is None:
            return
        signum, self._pending = self._pending, None
        try:
            if at_batch_start:
                with as_the_step_ended(trainer):
                    trainer.save_checkpoint(self.checkpoint)
            else:
                trainer.save_checkpoint(self.checkpoint)
            written: Path | None = self.checkpoint
        except OSError as err:
            print(f"warning: the checkpoint of step {trainer.global_step} could not be written ({err})")
            written = None
        # the process's own handler: the one from before the fit for SIGTERM (Lightning's would exit 0), the one
        # Lightning may have added for the others (its SLURM requeue on SIGUSR1)
        owner = self._before.get(signum) if signum == signal.SIGTERM else self._replaced.get(signum)
        if callable(owner) and owner is not signal.default_int_handler:
            owner(signum, None)  # e.g. submitit's: requeue and exit; if it returns, training goes on
            return
        raise TrainingInterrupted(signum, trainer.global_step, trainer.max_steps, written)

    def on_train_batch_start(self, trainer: L.Trainer, pl_module: L.LightningModule, batch: Any,
                             batch_idx: int) -> None:
        self._act(trainer, at_batch_start=True)

    def on_train_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        try:
            self._act(trainer, at_batch_start=False)
        finally:
            self._restore()

    def on_exception(self, trainer: L.Trainer, pl_module: L.LightningModule, exception: BaseException) -> None:
        self._restore()

    def teardown(self, trainer: L.Trainer, pl_module: L.LightningModule, stage: str) -> None:
        self._restore()

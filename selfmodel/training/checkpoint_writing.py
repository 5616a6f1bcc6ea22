"""How a training run writes its checkpoints: whole (atomically), named when they fail, and only once the step's
history is on disk.

- :class:`AtomicCheckpointIO` (a Lightning ``CheckpointIO`` plugin, for every checkpoint the trainer writes): the
  file is written through :func:`selfmodel.base.atomic.atomic_write`, so a kill while it is written leaves the
  previous checkpoint in place, and a failure (a full disk, a folder that cannot be written) names the file.
- :class:`StepCheckpoint` (``callbacks.model_checkpoint``): Lightning's ``ModelCheckpoint``, but a checkpoint due
  at a step is written at the start of the next step (at the end of the epoch or of training when there is
  none), when every row of that step has been logged (its training row is logged after the checkpoint hooks, its
  validation row after the validation that follows them) and the loggers are flushed with it
  (:class:`selfmodel.training.history.RunHistory`). A ``kill -9`` at any point then leaves a checkpoint whose
  steps' rows are all on disk, and the resumed run writes the rest: no row is lost for good. (Lightning's own
  order writes the checkpoint of a step before that step's validation: a kill in between resumes past the
  validation, whose row is never written.)
- :func:`as_the_step_ended`: a checkpoint written at the start of a step says the loop's state as it was when
  the step before ended (Lightning has already counted the next batch as ready then), so Lightning resumes it as
  a checkpoint of a finished step: after it, without running its validation again. Lightning counts the logged
  step once more when it skips that validation on resuming (it expects a checkpoint written before the count),
  so after a step that validated the count is saved one lower.

Example:
    >>> import lightning as L
    >>> checkpoint = StepCheckpoint(dirpath="run/checkpoints", save_last=True, every_n_train_steps=500)
    >>> trainer = L.Trainer(plugins=[AtomicCheckpointIO()], callbacks=[checkpoint])  # doctest: +SKIP
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import lightning as L
import torch
from lightning.fabric.plugins.io.torch_io import TorchCheckpointIO
from lightning.pytorch.callbacks import ModelCheckpoint

from selfmodel.base.atomic import atomic_write, named


@contextmanager
def as_the_step_ended(trainer: L.Trainer, validated: bool = False) -> Iterator[None]:
    """For a checkpoint written in ``on_train_batch_start``: the training batch counters as they were when the
    step before ended, for the ``with`` block (the batch Lightning has made ready is not counted). ``validated``:
    that step ran a validation (the logged step is saved one lower, see the module docstring)."""
    loop = trainer.fit_loop.epoch_loop
    progress = loop.batch_progress
    kept = (progress.total.ready, progress.current.ready, progress.is_last_batch, loop._batches_that_stepped)
    if progress.total.ready > progress.total.completed:
        progress.total.ready -= 1
        progress.current.ready -= 1
        progress.is_last_batch = False
    if validated:
        loop._batches_that_stepped -= 1
    try:
        yield
    finally:
        progress.total.ready, progress.current.ready, progress.is_last_batch, loop._batches_that_stepped = kept


class AtomicCheckpointIO(TorchCheckpointIO):
    """Checkpoints written whole or not at all, and a failure naming the file (see the module docstring)."""

    def save_checkpoint(self, checkpoint: dict[str, Any], path, storage_options: Any | None = None) -> None:
        if storage_options is not None:
            raise TypeError(f"{type(self).__name__} takes no storage_options, got {storage_options!r}")
        atomic_write(path, lambda f: torch.save(checkpoint, f))

    def remove_checkpoint(self, path) -> None:
        try:
            super().remove_checkpoint(path)
        except OSError as err:
            raise named(err, path, "remove") from err


class StepCheckpoint(ModelCheckpoint):
    """Lightning's ``ModelCheckpoint`` whose step checkpoints wait for the step's rows (module docstring)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._due: tuple[int, Any, Any, int] | None = None  # (global step, outputs, batch, batch index)
        self._validated_at: int | None = None  # the global step of the last validation

    def on_train_batch_end(self, trainer: L.Trainer, pl_module: L.LightningModule, outputs: Any, batch: Any,
                           batch_idx: int) -> None:
        self._due = (trainer.global_step, outputs, batch, batch_idx)  # written at the next step's start

    def write_due(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        """Write the checkpoint due at the step just ended, if any (what Lightning would have written then)."""
        if self._due is None:
            return
        step, outputs, batch, batch_idx = self._due
        self._due = None
        if step == trainer.global_step:
            super().on_train_batch_end(trainer, pl_module, outputs, batch, batch_idx)

    def on_validation_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if not trainer.sanity_checking:
            self._validated_at = trainer.global_step
        super().on_validation_end(trainer, pl_module)

    def on_train_batch_start(self, trainer: L.Trainer, pl_module: L.LightningModule, batch: Any,
                             batch_idx: int) -> None:
        with as_the_step_ended(trainer, validated=self._validated_at == trainer.global_step):
            self.write_due(trainer, pl_module)

    def on_train_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self.write_due(trainer, pl_module)  # epoch-end saves see the step's checkpoint as Lightning's would
        super().on_train_epoch_end(trainer, pl_module)

    def on_train_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self.write_due(trainer, pl_module)
        super().on_train_end(trainer, pl_module)

    def on_exception(self, trainer: L.Trainer, pl_module: L.LightningModule, exception: BaseException) -> None:
        self._due = None  # a step that raised is no step to keep
        super().on_exception(trainer, pl_module, exception)

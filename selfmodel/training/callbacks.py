"""The Lightning callbacks of a training run: the project's own, and those of the ``callbacks`` config group.

- :class:`ConfigInCheckpoint` writes the model kind, the resolved config and the data's fingerprint into every
  checkpoint (:mod:`selfmodel.training.checkpoints` reads them back);
- :class:`FiniteGuard` stops training at the first non-finite loss or parameter (the guards against NaN:
  :mod:`selfmodel.base.finite`);
- :func:`build_callbacks` instantiates the ``callbacks`` group (a plain ``ModelCheckpoint`` there becomes a
  :class:`~selfmodel.training.checkpoint_writing.StepCheckpoint`, whose checkpoints wait for their step's rows).

Only training imports this module (and Lightning): ``evaluate.py`` scores without either.
"""

from __future__ import annotations

import lightning as L
import torch
from lightning.pytorch.callbacks import LearningRateMonitor, ModelCheckpoint, ProgressBar
from omegaconf import DictConfig

from selfmodel.base.builders import instantiate_optional
from selfmodel.base.finite import NonFiniteError, describe_non_finite
from selfmodel.training.checkpoint_writing import StepCheckpoint
from selfmodel.training.checkpoints import CHECKPOINT_KEY


class ConfigInCheckpoint(L.Callback):
    """Stores the model kind, the resolved config and the fingerprint of the data trained on (the robot, joints,
    camera and kind of data) in every checkpoint, so a checkpoint rebuilds itself and knows what it models."""

    def __init__(self, kind: str, config: dict, fingerprint: dict | None = None) -> None:
        self.kind, self.config, self.fingerprint = kind, config, fingerprint

    def on_save_checkpoint(self, trainer: L.Trainer, pl_module: L.LightningModule, checkpoint: dict) -> None:
        checkpoint[CHECKPOINT_KEY] = {"kind": self.kind, "config": self.config, "fingerprint": self.fingerprint}


def _learning_rate(trainer: L.Trainer) -> float | None:
    try:
        return float(trainer.optimizers[0].param_groups[0]["lr"])
    except (AttributeError, IndexError, KeyError, TypeError):
        return None


def likely_cause(trainer: L.Trainer, pl_module: L.LightningModule) -> str:
    """A short guess at why training produced a non-finite value, with the setting to change."""
    lr = _learning_rate(trainer)
    configured = getattr(getattr(pl_module, "hparams", None), "get", lambda *_: None)("lr")
    if lr is not None and (lr > 0.1 or (configured is not None and float(configured) > 0.1)):
        return (f"learning rate {configured if configured is not None else lr:g} is far too high; lower "
                "model.module.lr (and model.module.lr_final)")
    if trainer.global_step == 0:
        return "the first step already diverged: check the inputs and model.module settings"
    return ("the optimisation diverged; lower model.module.lr or set trainer.gradient_clip_val=1.0")


class FiniteGuard(L.Callback):
    """Stop training at the first non-finite loss or parameter, with one line naming the step and the cause.

    The loss is checked before the backward pass, so the weights of that step are never touched; parameters
    are checked after each optimiser step (an overflow can come from a finite loss). The error is raised in
    ``on_train_batch_end`` before Lightning's checkpoint callbacks (which it runs last) see the step, so the
    last checkpoint on disk is the last finite one.
    """

    def on_before_backward(self, trainer: L.Trainer, pl_module: L.LightningModule, loss: torch.Tensor) -> None:
        if not bool(torch.isfinite(loss.detach()).all()):
            value = float(loss.detach().float().reshape(-1)[0])
            raise NonFiniteError(
                f"training stopped at step {trainer.global_step}: the loss is {value} (not finite); likely "
                f"cause: {likely_cause(trainer, pl_module)}. No metrics.json written; the last finite "
                "checkpoint (if any) is kept"
            )

    def on_train_batch_end(self, trainer: L.Trainer, pl_module: L.LightningModule, outputs, batch,
                           batch_idx: int) -> None:
        for name, p in pl_module.named_parameters():
            if not bool(torch.isfinite(p.detach()).all()):
                raise NonFiniteError(
                    f"training stopped at step {trainer.global_step}: parameter {name} is not finite "
                    f"({describe_non_finite(p.detach())}); likely cause: {likely_cause(trainer, pl_module)}. "
                    "No metrics.json written; the last finite checkpoint (if any) is kept"
                )


def build_callbacks(node: DictConfig | None, with_logger: bool, progress_bar: bool) -> list[L.Callback]:
    """The callbacks of the ``callbacks`` group in their order; a learning-rate monitor only ``with_logger``
    (Lightning refuses one without a logger), a progress bar only if ``progress_bar``
    (``trainer.enable_progress_bar``)."""
    out = []
    for sub in (node or {}).values():
        callback = instantiate_optional(sub)
        if callback is None:
            continue
        if isinstance(callback, LearningRateMonitor) and not with_logger:
            continue
        if isinstance(callback, ProgressBar) and not progress_bar:
            continue
        if type(callback) is ModelCheckpoint:  # the same callback, its step checkpoints after their step's rows
            callback.__class__ = StepCheckpoint
            callback._due = None
        out.append(callback)
    return out

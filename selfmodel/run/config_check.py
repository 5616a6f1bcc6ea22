"""The whole config of train.py / evaluate.py checked in one place, before any work: every refusal is one line
naming the full key.

:func:`check_config` runs before a run writes, renders or trains anything. It checks the keys, types, ranges and
the pipeline's own checks of :func:`selfmodel.config.values.check_values` (steps 1-5 there), and then:

6. the image operations fit the images: each built stage runs once on images of ``data.resolution``
   (:func:`selfmodel.config.combinations.check_image_fit`);
7. the folders the run writes (``paths.output_dir``, the render cache ``paths.cache_dir`` and ``data.cache_dir``)
   are folders this process may write, or can be made below one
   (:func:`selfmodel.base.locations.check_writable_folder`);
8. the model kind fits the command (``evaluate.py`` of a trainable kind needs ``ckpt_path``); for a training,
   the trainer's accelerator exists here, and the kind's own check (:attr:`ModelKind.check`; the self-model's
   downstream tasks' settings, including whether the trajectory's targets are within the arm's reach,
   :mod:`selfmodel.model_kinds.ffksm_tasks`) runs before the training budget is spent.

``evaluate.py`` neither imports nor builds what it does not use (so that scoring imports no Lightning, issue
17): the ``trainer`` and ``callbacks`` nodes; ``model.module`` of a kind scored without its training module
(its ``scorer`` checks that node against the checkpoint); the held-out grid and its denoiser
(``model.evaluation.grid``, ``model.evaluation.denoise``) unless the grid is scored; the accelerator; and a CSV
logger, whose final row the project writes (:mod:`selfmodel.training.loggers`; its keys are checked here). The ranges of
the schema still hold for every key (null passes in a node left out).

It sits just below the runner: it knows the model kinds (and imports only the kind that runs).
"""

from __future__ import annotations

from fnmatch import fnmatchcase
from pathlib import Path

import torch
from omegaconf import DictConfig

from selfmodel.base.locations import FolderError, cache_source, check_writable_folder
from selfmodel.config.combinations import check_image_fit
from selfmodel.config.values import ConfigError, check_values, resolved_tree, value_at
from selfmodel.model_kinds import MODEL_KINDS
from selfmodel.training.loggers import check_csv_logger, is_csv_logger

__all__ = ["ConfigError", "check_config", "check_values"]


def _check_kind(tree: dict, command: str) -> None:
    kind = value_at(tree, "model.kind")
    if kind not in MODEL_KINDS:
        raise ConfigError(f"model.kind must be one of {', '.join(MODEL_KINDS)}, got {kind!r}")
    trainable = MODEL_KINDS[kind].trainable
    if command == "train" and not trainable:
        raise ConfigError(f"model={kind} has nothing to train; use evaluate.py model={kind}")
    ckpt = tree.get("ckpt_path")
    if command == "evaluate" and trainable and ckpt is None:
        raise ConfigError(f"evaluate.py model={kind} needs ckpt_path=PATH (a checkpoint from train.py)")
    if ckpt is not None and not Path(str(ckpt)).is_file():
        raise ConfigError(f"ckpt_path: checkpoint not found: {ckpt}")


def _check_trainer(tree: dict) -> None:
    accelerator = value_at(tree, "trainer.accelerator")
    if accelerator in ("gpu", "cuda") and not torch.cuda.is_available():
        raise ConfigError(f"trainer.accelerator={accelerator} but no CUDA GPU is available here; use "
                          "trainer=default (CPU)")


#: the keys of the folders a run writes (fnmatch patterns of full keys), checked before any work
WRITTEN_FOLDERS = ("paths.output_dir", "paths.cache_dir", "data.cache_dir", "callbacks.*.dirpath", "logger.*.save_dir")


def _check_locations(tree: dict, command: str) -> None:
    keys = [k for k in _flat_keys(tree) if any(fnmatchcase(k, p) for p in WRITTEN_FOLDERS)]
    for key in keys:
        if command == "evaluate" and key.startswith("callbacks."):
            continue  # scoring makes no checkpoint
        value = value_at(tree, key)
        if not isinstance(value, str):
            continue
        try:
            check_writable_folder(key, str(value), cache_source(str(value)) if "cache" in key else "")
        except FolderError as err:
            raise ConfigError(str(err)) from None


def _flat_keys(node, prefix: str = "") -> list[str]:
    if not isinstance(node, dict):
        return [prefix]
    return [k for name, v in node.items() for k in _flat_keys(v, f"{prefix}.{name}" if prefix else str(name))]


def unused_by_evaluate(tree: dict) -> tuple[str, ...]:
    """The nodes ``evaluate.py`` does not build (see the module docstring); their CSV loggers' keys checked."""
    skip = ["trainer", "callbacks"]
    if MODEL_KINDS[value_at(tree, "model.kind")].scorer_path is not None:
        skip.append("model.module")
    if not value_at(tree, "model.evaluation.heldout_grid"):  # the held-out grid and its denoiser: not scored
        skip += ["model.evaluation.grid", "model.evaluation.denoise"]
    for name, node in (tree.get("logger") or {}).items():
        if isinstance(node, dict) and is_csv_logger(node):
            try:
                check_csv_logger(f"logger.{name}", node)
            except ValueError as err:
                raise ConfigError(str(err)) from None
            skip.append(f"logger.{name}")
    return tuple(skip)


def check_config(cfg: DictConfig, command: str = "train") -> None:
    """Refuse, with one :class:`ConfigError` line naming the full key, anything in ``cfg`` that cannot run
    ``command`` (``train`` or ``evaluate``); see the module docstring for what is checked."""
    tree = resolved_tree(cfg)
    _check_kind(tree, command)
    built = check_values(cfg, tree, skip=unused_by_evaluate(tree) if command == "evaluate" else ())
    check_image_fit(tree, built)  # operations that do not fit the images, before any render
    _check_locations(tree, command)
    if command == "train":
        _check_trainer(tree)
        MODEL_KINDS[value_at(tree, "model.kind")].check(cfg)  # e.g. the self-model's tasks, before training



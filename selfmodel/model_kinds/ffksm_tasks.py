"""The self-model's kind (``model=ffksm``) beyond build and evaluate: its check before training and its downstream
tasks after scoring, named by :data:`selfmodel.model_kinds.MODEL_KINDS`.

A module of its own so that only the commands that run the self-model import the tasks (their figures and
matplotlib); the registry imports it by its dotted path when the ffksm kind is run.
"""

from __future__ import annotations

from pathlib import Path

from omegaconf import DictConfig

from selfmodel.tasks.runners import run_configured_tasks
from selfmodel.tasks.settings import configured_task_configs


def check_ffksm(cfg: DictConfig) -> None:
    """A bad ``tasks.*`` setting fails now, not after training."""
    configured_task_configs(cfg)


def ffksm_tasks(model, datamodule, out_dir: Path, cfg: DictConfig) -> dict:
    """The downstream tasks ``tasks.run`` asks for, on the scored self-model and the run's own arm."""
    return run_configured_tasks(model, cfg, out_dir, simulator=getattr(datamodule, "simulator", None))


__all__ = ["check_ffksm", "ffksm_tasks"]

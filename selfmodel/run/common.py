"""What a training run and a scoring run share: the start (the config checked, the folder claimed, threads and
seeds set) and the end (the test split scored, the tasks, ``metrics.json``)."""

from __future__ import annotations

import random
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import DictConfig
from torch import nn

from selfmodel.base.builders import apply_threads
from selfmodel.data.frame_module import FrameDataModule
from selfmodel.model_kinds import ModelKind, model_kind
from selfmodel.run.config_check import check_config
from selfmodel.run.folder import claim, write_metrics


def seed_everything(seed: int) -> None:
    """Seed Python's, NumPy's and torch's global generators (what ``lightning.seed_everything`` seeds)."""
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def start(cfg: DictConfig, command: str) -> tuple[float, Path, ModelKind]:
    """Check the whole config for ``command`` (``train`` / ``evaluate``) before any work, claim the run folder
    (never one holding another config's results), set the thread count; the start time, folder and kind."""
    started = time.time()
    out_dir = Path(cfg.paths.output_dir)
    check_config(cfg, command)
    claim(cfg, out_dir)
    kind = model_kind(cfg.model.kind)
    apply_threads(cfg)
    return started, out_dir, kind


def score_and_finish(
    kind: ModelKind, model: nn.Module, datamodule: FrameDataModule, out_dir: Path, cfg: DictConfig,
    metrics: dict[str, Any], started: float, finish_loggers: Callable[[dict], None],
) -> dict[str, Any]:
    """Score ``model`` on the test split (``time/score_s``), run the kind's tasks, hand the metrics to the
    loggers and write ``metrics.json``."""
    scoring = time.time()
    metrics.update(kind.evaluate(model, datamodule, out_dir, cfg))
    metrics["time/score_s"] = time.time() - scoring  # the test split's scores, before the tasks
    metrics.update(kind.tasks(model, datamodule, out_dir, cfg))
    finish_loggers(metrics)
    return write_metrics(metrics, out_dir, started)

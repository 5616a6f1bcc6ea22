"""What a training run and a scoring run share: the start (the config checked, the folder locked and claimed,
a finished run recognised, threads and seeds set) and the end (the test split scored, the tasks,
``metrics.json``)."""

from __future__ import annotations

import json
import random
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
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
from selfmodel.run.folder import METRICS_FILE, claim, same_run, write_metrics
from selfmodel.run.folder_lock import folder_lock


def seed_everything(seed: int) -> None:
    """Seed Python's, NumPy's and torch's global generators (what ``lightning.seed_everything`` seeds)."""
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def finished_metrics(cfg: DictConfig, out_dir: Path) -> dict | None:
    """The metrics of an earlier run of exactly this config in ``out_dir``, if it finished (by content: a moved
    or copied folder counts, see ``selfmodel.run.folder``)."""
    metrics = Path(out_dir) / METRICS_FILE
    if not (metrics.is_file() and same_run(cfg, out_dir)):
        return None
    try:
        return json.loads(metrics.read_text())
    except ValueError:  # an unreadable result is no result: run it again
        return None


@dataclass
class RunStart:
    """A run that may start: when it started, its folder, its model kind, and the metrics of an earlier run of the
    same config that finished there (None: there is work to do)."""

    started: float
    out_dir: Path
    kind: ModelKind
    finished: dict | None = None


@contextmanager
def run_folder(cfg: DictConfig, command: str) -> Iterator[RunStart]:
    """The start of ``command`` (``train`` / ``evaluate``), held for the ``with`` block: the whole config checked
    before any work, the run folder locked (one writer: :mod:`selfmodel.run.folder_lock`) and claimed (never one
    holding another config's results), the thread count set. A run of this config that finished in the folder
    is not run again: ``finished`` holds its metrics and the folder is left as it is."""
    started = time.time()
    out_dir = Path(cfg.paths.output_dir)
    check_config(cfg, command)
    with folder_lock(out_dir, command):
        claim(cfg, out_dir)
        done = finished_metrics(cfg, out_dir)
        if done is not None:
            print(f"{out_dir}: already finished, skipped (metrics.json of this config); nothing was run or written")
        kind = model_kind(cfg.model.kind)
        apply_threads(cfg)
        yield RunStart(started, out_dir, kind, done)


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

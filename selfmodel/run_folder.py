"""A run's folder: the resolved config it was run with, whether a folder holds a run of a given config, and
``metrics.json``.

An interrupted or finished run is recognised by its ``config_resolved.yaml`` (output paths aside), so a
re-run sweep resumes or skips it. A leaf beside the runner (only the atomic writes below it).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf

from selfmodel.atomic import atomic_write_json, atomic_write_text

CONFIG_FILE = "config_resolved.yaml"
METRICS_FILE = "metrics.json"


def _without_paths(resolved: dict) -> dict:
    return {k: v for k, v in resolved.items() if k != "paths"}


def same_run_config(cfg: DictConfig, out_dir: Path) -> bool:
    """True when ``out_dir`` holds a run of exactly ``cfg`` (output paths aside)."""
    path = Path(out_dir) / CONFIG_FILE
    if not path.is_file():
        return False
    before = OmegaConf.to_container(OmegaConf.load(path), resolve=False)
    return _without_paths(before) == _without_paths(OmegaConf.to_container(cfg, resolve=True))


def write_run_config(cfg: DictConfig, out_dir: Path) -> dict:
    """Write ``config_resolved.yaml`` into ``out_dir``; returns the resolved config as a plain dict."""
    resolved = OmegaConf.to_container(cfg, resolve=True)
    atomic_write_text(Path(out_dir) / CONFIG_FILE, OmegaConf.to_yaml(resolved))
    return resolved


def write_metrics(metrics: dict[str, Any], out_dir: Path, started: float) -> dict[str, Any]:
    """Numbers as floats, ``time/total_s`` since ``started`` (``time.time()``), written to ``metrics.json``."""
    metrics = {k: (float(v) if isinstance(v, (int, float, torch.Tensor)) else v) for k, v in metrics.items()}
    metrics["time/total_s"] = time.time() - started
    atomic_write_json(Path(out_dir) / METRICS_FILE, metrics)
    return metrics

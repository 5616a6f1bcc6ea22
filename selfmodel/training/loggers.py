"""Experiment loggers from the ``logger`` config group (CSV by default; TensorBoard; wandb, offline-friendly).

Training hands Lightning the instantiated loggers (:func:`build_loggers`). A scoring run logs one row, its final
metrics (:func:`evaluation_loggers`): a CSV logger's row is written here, in Lightning's ``CSVLogger`` layout and
format (``save_dir/name/version/metrics.csv``, sorted columns, ``step`` 0), so ``evaluate.py`` with the default
``logger=csv`` imports no Lightning; any other logger is instantiated and given the row.
"""

from __future__ import annotations

import csv
import io
import os
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from selfmodel.base.atomic import atomic_write_text

CSV_LOGGERS = ("lightning.pytorch.loggers.CSVLogger", "lightning.pytorch.loggers.csv_logs.CSVLogger")
#: the settings of Lightning's CSVLogger that a scoring run's row follows
CSV_SETTINGS = ("save_dir", "name", "version", "prefix", "flush_logs_every_n_steps")


def wandb_has_credentials() -> bool:
    """True when the user has configured a wandb key (environment or ``wandb login``'s netrc entry)."""
    if os.environ.get("WANDB_API_KEY"):
        return True
    netrc = Path(os.environ.get("NETRC", Path.home() / ".netrc"))
    return netrc.is_file() and "api.wandb.ai" in netrc.read_text(errors="ignore")


def numbers(metrics: Mapping[str, Any]) -> dict[str, float]:
    """The metrics that are numbers, as floats (what a logger records)."""
    return {k: float(v) for k, v in metrics.items() if isinstance(v, (int, float))}


def build_loggers(cfg: DictConfig | None) -> list:
    """Instantiate every logger of the group; ``offline: auto`` for wandb means offline without a key."""
    if cfg is None:
        return []
    loggers = []
    for node in cfg.values():
        node = OmegaConf.to_container(node, resolve=True)
        if "wandb" in str(node.get("_target_", "")).lower():
            if node.get("offline", "auto") == "auto":
                node["offline"] = not wandb_has_credentials()
            os.environ.setdefault("WANDB_SILENT", "true")
        loggers.append(instantiate(node, _convert_="all"))
    return loggers


def finish_loggers(loggers: list, metrics: dict) -> None:
    """Log the final metrics to every logger and close runs (so multirun jobs do not share a wandb run)."""
    flat = numbers(metrics)
    for logger in loggers:
        logger.log_metrics(flat)
        logger.finalize("success")
        experiment = getattr(logger, "_experiment", None)
        if experiment is not None and hasattr(experiment, "finish"):
            experiment.finish()


def is_csv_logger(node: Mapping) -> bool:
    """Whether a ``logger`` node builds Lightning's CSV logger."""
    return str(node.get("_target_", "")) in CSV_LOGGERS


def check_csv_logger(key: str, node: Mapping) -> None:
    """Refuse a CSV logger node (at ``key``, e.g. ``logger.csv``) whose row this module cannot write as
    Lightning's would: a key CSVLogger does not take, or no ``save_dir`` string (Lightning requires one)."""
    for name in node:
        if not (name.startswith("_") and name.endswith("_")) and name not in CSV_SETTINGS:
            raise ValueError(f"{key}.{name} is not a setting of CSVLogger ({key}); allowed: {', '.join(CSV_SETTINGS)}")
    if not isinstance(node.get("save_dir"), str):
        raise ValueError(f"{key}.save_dir must be a folder (a string), got {node.get('save_dir')!r}")


def csv_log_dir(node: Mapping) -> Path:
    """The folder Lightning's CSVLogger of ``node`` writes into: ``save_dir/name/version``, where a version
    that is null takes the next free ``version_N`` and an integer N is ``version_N``."""
    root = Path(str(node["save_dir"])) / str(node.get("name", "lightning_logs") or "")
    version = node.get("version")
    if version is None:  # Lightning's count: every folder version_N[_...] takes N
        taken = [int(d.name.split("_")[1]) for d in (root.iterdir() if root.is_dir() else [])
                 if d.is_dir() and d.name.startswith("version_") and d.name.split("_")[1].isdigit()]
        version = max(taken, default=-1) + 1
    return root / (version if isinstance(version, str) else f"version_{version}")


def write_csv_row(node: Mapping, metrics: Mapping[str, Any]) -> Path:
    """Write ``metrics`` as the one row (``step`` 0) of a CSV logger's ``metrics.csv``, as Lightning's would
    after logging them once; returns the file."""
    prefix = str(node.get("prefix") or "")
    row = {f"{prefix}-{k}" if prefix else k: v for k, v in metrics.items()}
    row["step"] = 0
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=sorted(row), lineterminator="\r\n")
    writer.writeheader()
    writer.writerow(row)
    path = csv_log_dir(node) / "metrics.csv"
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, buf.getvalue())
    return path


def evaluation_loggers(cfg: DictConfig | None) -> Callable[[dict], None]:
    """The loggers of a scoring run, made before it scores (a bad logger fails before the work): returns the
    function that logs the final metrics to each (see the module docstring) and closes them."""
    csv_nodes, others = [], {}
    for name, node in (cfg or {}).items():
        plain = OmegaConf.to_container(node, resolve=True)  # resolved against the whole config
        if is_csv_logger(plain):
            csv_nodes.append(plain)
        else:
            others[name] = plain
    loggers = build_loggers(OmegaConf.create(others)) if others else []

    def finish(metrics: dict) -> None:
        for node in csv_nodes:
            write_csv_row(node, numbers(metrics))
        finish_loggers(loggers, metrics)

    return finish

"""Experiment loggers from the ``logger`` config group (CSV by default; TensorBoard; wandb, offline-friendly)."""

from __future__ import annotations

import os
from pathlib import Path

from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf


def wandb_has_credentials() -> bool:
    """True when the user has configured a wandb key (environment or ``wandb login``'s netrc entry)."""
    if os.environ.get("WANDB_API_KEY"):
        return True
    netrc = Path(os.environ.get("NETRC", Path.home() / ".netrc"))
    return netrc.is_file() and "api.wandb.ai" in netrc.read_text(errors="ignore")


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
    flat = {k: float(v) for k, v in metrics.items() if isinstance(v, (int, float))}
    for logger in loggers:
        logger.log_metrics(flat)
        logger.finalize("success")
        experiment = getattr(logger, "_experiment", None)
        if experiment is not None and hasattr(experiment, "finish"):
            experiment.finish()

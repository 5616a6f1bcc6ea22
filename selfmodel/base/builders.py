"""Building the run's parts from a composed config: optional nodes, the datamodule with its background and
noise, the thread count (the Lightning callbacks of training: :mod:`selfmodel.training.callbacks`).

Shared by the runner, the model kinds' build functions, the tasks and the tuning command. A leaf module (no
project imports): what it builds is named by the config's ``_target_`` entries.
"""

from __future__ import annotations

import torch
from hydra.utils import instantiate
from omegaconf import DictConfig


def instantiate_optional(node):
    """Instantiate a config node, or None when the node is absent or names no ``_target_``."""
    if node is None or "_target_" not in node:
        return None
    return instantiate(node)


def build_datamodule(cfg: DictConfig):
    """The datamodule with its background and noise objects instantiated."""
    background = instantiate_optional(cfg.get("background"))
    noise = instantiate_optional(cfg.get("noise"))
    return instantiate(cfg.data, background=background, noise=noise)


def apply_threads(cfg: DictConfig) -> None:
    """``num_threads``: torch's CPU thread count (null leaves torch's default)."""
    n = cfg.get("num_threads")
    if n is not None:
        if int(n) < 1:
            raise ValueError(f"num_threads must be >= 1 or null, got {n}")
        torch.set_num_threads(int(n))

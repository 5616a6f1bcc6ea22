"""``model=denoise``: the configured denoiser, scored without training (evaluate.py)."""

from __future__ import annotations

from hydra.utils import instantiate
from torch import nn

from selfmodel.denoise.base import Identity


def build_denoiser(cfg, datamodule, trained: dict | None = None) -> nn.Module:
    """``cfg.denoise`` instantiated; :class:`Identity` when the node is absent or names no ``_target_``."""
    node = cfg.get("denoise")
    return instantiate(node) if node is not None and "_target_" in node else Identity()

"""``model=denoise``: the configured denoiser, scored without training (evaluate.py)."""

from __future__ import annotations

from torch import nn


def build_denoiser(cfg, datamodule, trained: dict | None = None) -> nn.Module:
    from selfmodel.denoise.base import Identity
    from selfmodel.runner import instantiate_optional

    return instantiate_optional(cfg.get("denoise")) or Identity()

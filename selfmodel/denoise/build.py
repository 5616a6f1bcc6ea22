"""``model=denoise``: the configured denoiser, scored without training (evaluate.py)."""

from __future__ import annotations

from torch import nn

from selfmodel.builders import instantiate_optional


def build_denoiser(cfg, datamodule, trained: dict | None = None) -> nn.Module:
    from selfmodel.denoise.base import Identity

    return instantiate_optional(cfg.get("denoise")) or Identity()

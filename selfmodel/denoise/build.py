"""``model=denoise``: the configured denoiser, scored without training (evaluate.py)."""

from __future__ import annotations

from torch import nn

from selfmodel.guards import guard_stage


def build_denoiser(cfg, datamodule, trained: dict | None = None) -> nn.Module:
    from selfmodel.denoise.base import Identity
    from selfmodel.runner import instantiate_optional

    return guard_stage(instantiate_optional(cfg.get("denoise")) or Identity(), "denoiser")  # issue 14

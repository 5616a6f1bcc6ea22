"""``model=denoise``: the configured denoiser, scored without training (evaluate.py)."""

from __future__ import annotations

from torch import nn

from selfmodel.base.builders import instantiate_optional
from selfmodel.base.finite import guard_stage
from selfmodel.denoise.base import Identity


def build_denoiser(cfg, datamodule, trained: dict | None = None) -> nn.Module:
    """``cfg.denoise`` instantiated; :class:`Identity` when the node is absent or names no ``_target_``. Its
    output is checked to be finite on every call (a NaN raises, naming the denoiser stage)."""
    return guard_stage(instantiate_optional(cfg.get("denoise")) or Identity(), "denoiser")

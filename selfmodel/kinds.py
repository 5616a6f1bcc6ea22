"""The model kinds that train.py / evaluate.py know (``model.kind``), each with how to build and score it.

Build and evaluate functions are named by import path and imported on use, so one kind's dependencies are not
needed to run another.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass


@dataclass(frozen=True)
class Kind:
    name: str
    trainable: bool
    build_path: str  # "module:function" -> build(cfg, datamodule, trained=None) -> nn.Module
    evaluate_path: str  # "module:function" -> evaluate(model, datamodule, out_dir, cfg) -> dict

    @staticmethod
    def _load(path: str):
        module, func = path.split(":")
        return getattr(importlib.import_module(module), func)

    def build(self, cfg, datamodule, trained: dict | None = None):
        return self._load(self.build_path)(cfg, datamodule, trained=trained)

    def evaluate(self, model, datamodule, out_dir, cfg) -> dict:
        return self._load(self.evaluate_path)(model, datamodule, out_dir, cfg)


KINDS: dict[str, Kind] = {
    "ffksm": Kind(
        "ffksm", True, "selfmodel.ffksm.build:build_ffksm", "selfmodel.ffksm.evaluate:evaluate_ffksm"
    ),
    "segmenter": Kind(
        "segmenter",
        True,
        "selfmodel.segment.build:build_segmenter",
        "selfmodel.segment.evaluate:evaluate_segmenter",
    ),
    "denoise": Kind(
        "denoise",
        False,
        "selfmodel.denoise.build:build_denoiser",
        "selfmodel.denoise.evaluate:evaluate_denoiser",
    ),
}


def get_kind(name: str) -> Kind:
    if name not in KINDS:
        raise ValueError(f"unknown model.kind {name!r}; allowed: {', '.join(KINDS)}")
    return KINDS[name]

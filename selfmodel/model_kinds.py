"""The model kinds that train.py / evaluate.py know (``model.kind``): how each is built, scored, checked before
training, and which downstream tasks run on it after scoring.

One plain registry, imported by the runner: the runner asks the kind, never tests its name. A new kind is one
entry here (its build and evaluate functions live in its own package).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from omegaconf import DictConfig

from selfmodel.denoise.build import build_denoiser
from selfmodel.denoise.evaluate import evaluate_denoiser
from selfmodel.ffksm.build import build_ffksm
from selfmodel.ffksm.evaluate import evaluate_ffksm
from selfmodel.segment.build import build_segmenter
from selfmodel.segment.evaluate import evaluate_segmenter
from selfmodel.tasks.runners import run_configured_tasks
from selfmodel.tasks.settings import configured_task_configs


def _no_check(cfg: DictConfig) -> None:
    return None


def _no_tasks(model, datamodule, out_dir: Path, cfg: DictConfig) -> dict:
    return {}


def _check_ffksm(cfg: DictConfig) -> None:
    """A bad ``tasks.*`` setting fails now, not after training."""
    configured_task_configs(cfg)


def _ffksm_tasks(model, datamodule, out_dir: Path, cfg: DictConfig) -> dict:
    """The downstream tasks ``tasks.run`` asks for, on the scored self-model and the run's own arm."""
    return run_configured_tasks(model, cfg, out_dir, simulator=getattr(datamodule, "simulator", None))


@dataclass(frozen=True)
class ModelKind:
    """What the runner needs of a model kind.

    ``build(cfg, datamodule, trained=None) -> nn.Module`` (``trained``: a loaded checkpoint);
    ``evaluate(model, datamodule, out_dir, cfg) -> {"test/...": value}``; ``check(cfg)`` raises on a setting
    that would fail only after training; ``tasks(model, datamodule, out_dir, cfg) -> {"task/...": value}``.
    """

    name: str
    trainable: bool
    build: Callable
    evaluate: Callable[..., dict]
    check: Callable[[DictConfig], None] = _no_check
    tasks: Callable[..., dict] = _no_tasks


MODEL_KINDS: dict[str, ModelKind] = {
    "ffksm": ModelKind("ffksm", True, build_ffksm, evaluate_ffksm, check=_check_ffksm, tasks=_ffksm_tasks),
    "segmenter": ModelKind("segmenter", True, build_segmenter, evaluate_segmenter),
    "denoise": ModelKind("denoise", False, build_denoiser, evaluate_denoiser),
}


def model_kind(name: str) -> ModelKind:
    if name not in MODEL_KINDS:
        raise ValueError(f"unknown model.kind {name!r}; allowed: {', '.join(MODEL_KINDS)}")
    return MODEL_KINDS[name]

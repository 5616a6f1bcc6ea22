"""The model kinds that train.py / evaluate.py know (``model.kind``): how each is built, scored, checked before
training, and which downstream tasks run on it after scoring.

One plain registry, imported by the runner: the runner asks the kind, never tests its name. A new kind is one
entry here (its build and evaluate functions live in its own package).

Why dotted paths: the registry is a plugin table. Each kind names its functions as ``"package.module:function"``
and :func:`resolve` imports that module (``importlib``) the first time the function is asked for, once, so a
command imports the kind it runs and no other: ``evaluate.py model=segmenter`` does not import the self-model's
package and its figures (docs/segmenter.md), ``train.py`` (FFKSM) not the
segmenter's. The kinds' packages are below this module (entry points -> runner -> model kinds -> parts), so
this is not an import hidden in a function to dodge a cycle: nothing here is imported for its side effects,
and a path that names no function fails the registry's test (``tests/test_model_kinds.py``).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from functools import cache

from omegaconf import DictConfig


@cache
def resolve(path: str) -> Callable:
    """The function a ``"package.module:function"`` path names (its module imported on the first call).

    Example:
        >>> resolve("selfmodel.model_kinds:no_check")(None) is None
        True
    """
    module, sep, name = path.partition(":")
    if not sep or not module or not name:
        raise ValueError(f"a model kind's function must be named 'package.module:function', got {path!r}")
    func = getattr(importlib.import_module(module), name)
    if not callable(func):
        raise TypeError(f"{path} is not a function")
    return func


def no_check(cfg: DictConfig) -> None:
    """A kind with nothing to check before training."""
    return None


def no_tasks(model, datamodule, out_dir, cfg: DictConfig) -> dict:
    """A kind with no downstream tasks: adds no keys."""
    return {}


@dataclass(frozen=True)
class ModelKind:
    """What the runner needs of a model kind, each function named by its dotted path (see the module docstring).

    ``build(cfg, datamodule, trained=None) -> nn.Module`` (``trained``: a loaded checkpoint);
    ``evaluate(model, datamodule, out_dir, cfg) -> {"test/...": value}``; ``check(cfg)`` raises on a setting
    that would fail only after training; ``tasks(model, datamodule, out_dir, cfg) -> {"task/...": value}``.
    ``scorer(cfg, checkpoint) -> nn.Module`` (optional): the model ``evaluate.py`` scores, built from the
    checkpoint without the kind's training module (no Lightning); it checks ``model.module`` against the
    checkpoint itself, so the config check leaves that node to it. ``bound_to_data``: the model is of one robot
    seen by one camera (the self-model), so its checkpoint is scored, resumed or fine-tuned only on the data it
    was trained on (``selfmodel.training.checkpoints.check_same_data``); a segmenter is meant for other frames.
    """

    name: str
    trainable: bool
    build_path: str
    evaluate_path: str
    check_path: str = "selfmodel.model_kinds:no_check"
    tasks_path: str = "selfmodel.model_kinds:no_tasks"
    scorer_path: str | None = None
    bound_to_data: bool = False

    @property
    def build(self) -> Callable:
        return resolve(self.build_path)

    @property
    def evaluate(self) -> Callable[..., dict]:
        return resolve(self.evaluate_path)

    @property
    def check(self) -> Callable[[DictConfig], None]:
        return resolve(self.check_path)

    @property
    def tasks(self) -> Callable[..., dict]:
        return resolve(self.tasks_path)

    @property
    def scorer(self) -> Callable | None:
        return resolve(self.scorer_path) if self.scorer_path is not None else None


MODEL_KINDS: dict[str, ModelKind] = {
    "ffksm": ModelKind(
        "ffksm", True, "selfmodel.ffksm.build:build_ffksm", "selfmodel.ffksm.evaluate:evaluate_ffksm",
        check_path="selfmodel.model_kinds.ffksm_tasks:check_ffksm",
        tasks_path="selfmodel.model_kinds.ffksm_tasks:ffksm_tasks", bound_to_data=True,
    ),
    "segmenter": ModelKind(
        "segmenter", True, "selfmodel.segment.build:build_segmenter", "selfmodel.segment.evaluate:evaluate_segmenter",
        scorer_path="selfmodel.segment.learned:segmenter_from_checkpoint",
    ),
    "denoise": ModelKind(
        "denoise", False, "selfmodel.denoise.build:build_denoiser", "selfmodel.denoise.evaluate:evaluate_denoiser"
    ),
}


def model_kind(name: str) -> ModelKind:
    if name not in MODEL_KINDS:
        raise ValueError(f"unknown model.kind {name!r}; allowed: {', '.join(MODEL_KINDS)}")
    return MODEL_KINDS[name]

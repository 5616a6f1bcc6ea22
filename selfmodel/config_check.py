"""The whole config of train.py / evaluate.py checked in one place, before any work: every refusal is one line
naming the full key.

:func:`check_config` runs before a run writes, renders or trains anything. It checks the keys, types, ranges and
the pipeline's own checks of :func:`selfmodel.config_values.check_values` (steps 1-5 there), and then:

6. the model kind fits the command (``evaluate.py`` of a trainable kind needs ``ckpt_path``), the trainer's
   accelerator exists here, and for a self-model training, the downstream tasks' settings, including whether
   the trajectory's targets are within the arm's reach, are checked before the training budget is spent.

It sits just below the runner: it knows the model kinds and the tasks.
"""

from __future__ import annotations

import math
from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf

from selfmodel.config_values import ConfigError, check_values, resolved_tree, value_at
from selfmodel.model_kinds import MODEL_KINDS
from selfmodel.tasks.settings import configured_task_configs
from selfmodel.tasks.trajectory import check_reachable, spiral, straight_reach
from sim.arm import ArmSimulator
from sim.robot import options_from_config
from sim.variants import VARIANTS

__all__ = ["ConfigError", "arm_reach", "check_config", "check_tasks", "check_values"]


def _check_kind(tree: dict, command: str) -> None:
    kind = value_at(tree, "model.kind")
    if kind not in MODEL_KINDS:
        raise ConfigError(f"model.kind must be one of {', '.join(MODEL_KINDS)}, got {kind!r}")
    trainable = MODEL_KINDS[kind].trainable
    if command == "train" and not trainable:
        raise ConfigError(f"model={kind} has nothing to train; use evaluate.py model={kind}")
    ckpt = tree.get("ckpt_path")
    if command == "evaluate" and trainable and ckpt is None:
        raise ConfigError(f"evaluate.py model={kind} needs ckpt_path=PATH (a checkpoint from train.py)")
    if ckpt is not None and not Path(str(ckpt)).is_file():
        raise ConfigError(f"ckpt_path: checkpoint not found: {ckpt}")


def _check_trainer(tree: dict) -> None:
    accelerator = value_at(tree, "trainer.accelerator")
    if accelerator in ("gpu", "cuda") and not torch.cuda.is_available():
        raise ConfigError(f"trainer.accelerator={accelerator} but no CUDA GPU is available here; use "
                          "trainer=default (CPU)")


def arm_reach(data: dict) -> float:
    """How far the end effector of the arm that ``data`` (the resolved ``data`` node) simulates reaches from the
    shoulder (metres): the project's arm or a robot file (``data.robot``, docs/robots.md), in its variant, measured
    as the trajectory task measures it (:func:`selfmodel.tasks.trajectory.straight_reach`)."""
    options = options_from_config(
        data.get("robot"), str(data.get("variant") or "intact"), data.get("variant_link"), data.get("joints"),
        data.get("joint_limits"), data.get("rest"), data.get("mask_base"), data.get("package_dirs") or (),
        data.get("ee_body"),
    )
    return straight_reach(ArmSimulator(options.variant, 8, robot=options))


def check_tasks(cfg: DictConfig, tree: dict) -> None:
    """The downstream tasks a self-model run will do after training: names, keys, values, reachability."""
    try:
        configs = configured_task_configs(cfg)
    except ValueError as err:
        raise ConfigError(f"tasks: {err}") from None
    if "trajectory" in configs:
        c = OmegaConf.to_container(configs["trajectory"], resolve=True)
        for name in ("steps", "first_steps", "restarts", "floor_restarts"):
            if not (isinstance(c.get(name), int) and not isinstance(c.get(name), bool) and c[name] >= 1):
                raise ConfigError(f"tasks.trajectory.{name} must be an integer >= 1, got {c.get(name)!r}")
        for name in ("lr", "rest_weight"):
            v = c.get(name)
            if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v >= 0):
                raise ConfigError(f"tasks.trajectory.{name} must be a number >= 0, got {v!r}")
        reach = arm_reach(value_at(tree, "data") or {})  # a bad robot file is the data's own error, not the spiral's
        try:
            sp = c["spiral"]
            targets = spiral(**{**sp, "centre": tuple(sp["centre"]) if isinstance(sp.get("centre"), list)
                                else sp.get("centre")})
            check_reachable(targets, reach)
        except (ValueError, TypeError) as err:
            raise ConfigError(f"tasks.trajectory.spiral: {err}") from None
    if "damage" in configs:
        c = OmegaConf.to_container(configs["damage"], resolve=True)
        damaged = [v for v in VARIANTS if v != "intact"]
        if c.get("variant") not in damaged:
            raise ConfigError(f"tasks.damage.variant must be one of {', '.join(damaged)}, got {c.get('variant')!r}")
        frames = c.get("recover", {}).get("frames")
        if not (isinstance(frames, list) and frames and all(isinstance(n, int) and n >= 1 for n in frames)):
            raise ConfigError(f"tasks.damage.recover.frames must be a list of integers >= 1, got {frames!r}")
        for name in ("n_calibration", "n_intact", "n_damaged", "window"):
            v = c.get("detect", {}).get(name)
            if not (isinstance(v, int) and not isinstance(v, bool) and v >= 1):
                raise ConfigError(f"tasks.damage.detect.{name} must be an integer >= 1, got {v!r}")


def check_config(cfg: DictConfig, command: str = "train") -> None:
    """Refuse, with one :class:`ConfigError` line naming the full key, anything in ``cfg`` that cannot run
    ``command`` (``train`` or ``evaluate``); see the module docstring for what is checked."""
    tree = resolved_tree(cfg)
    _check_kind(tree, command)
    check_values(cfg, tree)
    _check_trainer(tree)
    if command == "train" and value_at(tree, "model.kind") == "ffksm":
        check_tasks(cfg, tree)



"""The self-model's kind (``model=ffksm``) beyond build and evaluate: its check before training and its downstream
tasks after scoring, named by :data:`selfmodel.model_kinds.MODEL_KINDS`.

A module of its own so that only the commands that run the self-model import the tasks (their figures and
matplotlib); the registry imports it by its dotted path when the ffksm kind is run.
"""

from __future__ import annotations

import math
from pathlib import Path

from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from selfmodel.config.values import ConfigError, resolved_tree, value_at
from selfmodel.tasks.runners import run_configured_tasks
from selfmodel.tasks.settings import configured_task_configs
from selfmodel.tasks.trajectory import check_reachable, spiral, straight_reach
from sim.arm import ArmSimulator
from sim.damage import VARIANTS
from sim.robot import options_from_config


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


def check_joint_count(cfg: DictConfig, tree: dict) -> None:
    """A joint count given in ``model.module.field.n_joints`` is the data's (the robot's, the file's), else one
    :class:`ConfigError` naming both: the self-model's input is one angle per joint of the data."""
    given = value_at(tree, "model.module.field.n_joints")
    if given is None:  # the default: the data's count
        return
    data = instantiate(cfg.data, background=None, noise=None)  # no frame is made: the robot or the file's header
    if int(given) != int(data.n_joints):
        raise ConfigError(f"model.module.field.n_joints={given} but the data has {data.n_joints} joints "
                          f"({type(data).__name__}); leave it to the data (model.module.field.n_joints=null) or set "
                          f"model.module.field.n_joints={data.n_joints}")


def check_ffksm(cfg: DictConfig) -> None:
    """A bad ``tasks.*`` setting, or a joint count that is not the data's, fails now, not after training (one
    :class:`ConfigError` line naming the key)."""
    tree = resolved_tree(cfg)
    check_joint_count(cfg, tree)
    check_tasks(cfg, tree)


def ffksm_tasks(model, datamodule, out_dir: Path, cfg: DictConfig) -> dict:
    """The downstream tasks ``tasks.run`` asks for, on the scored self-model and the run's own arm."""
    return run_configured_tasks(model, cfg, out_dir, simulator=getattr(datamodule, "simulator", None))


__all__ = ["arm_reach", "check_ffksm", "check_joint_count", "check_tasks", "ffksm_tasks"]

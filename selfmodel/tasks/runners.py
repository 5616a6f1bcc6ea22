"""Running the downstream tasks on a self-model in hand: the trajectory, damage detection and recovery, and
the tasks a training run asks for (``train.py tasks.run=[...]``).

Each task writes ``task_<task>.json`` (flat ``task/...`` keys; damage: ``task_damage_<variant>.json``) and a
figure beside it. ``run_trajectory`` and ``run_damage`` are what a sweep calls with a model it already holds.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf

from selfmodel.base.atomic import atomic_write_json
from selfmodel.base.builders import build_datamodule
from selfmodel.tasks.chain_ik import ChainEndEffector, follow_chain
from selfmodel.tasks.damage import detect_damage, recover
from selfmodel.tasks.figures import damage_figure, trajectory_figure
from selfmodel.tasks.settings import configured_task_configs
from selfmodel.tasks.trajectory import SoftEndEffector, follow_trajectory, ik_floor, joint_bounds, spiral

CHAIN_KEYS = ("resolution", "relinearize", "retry_tolerance")  # estimate settings of the chain only


def _plain(cfg) -> dict:
    return OmegaConf.to_container(cfg, resolve=True) if isinstance(cfg, DictConfig) else dict(cfg)


def run_trajectory(model, simulator, cfg) -> tuple[dict, dict]:
    """Follow the configured spiral with ``model`` (an FFKSMModule) on ``simulator``'s arm.

    Returns (flat ``task/...`` metrics, arrays: targets, achieved, predicted, floor (T, 3), error (T,), q (T, 4)).
    """
    c = _plain(cfg)
    started = time.perf_counter()
    targets = spiral(**{**c["spiral"], "centre": tuple(c["spiral"]["centre"])})
    activation = getattr(getattr(model, "renderer", None), "activation", "relu")
    estimate = dict(c["estimate"])
    method = estimate.pop("method", "chain")
    chain = {key: estimate.pop(key) for key in CHAIN_KEYS if key in estimate}
    generator = torch.Generator().manual_seed(int(c["seed"]))
    radius = float(simulator.workspace[1])
    if method == "chain":
        lo, hi = joint_bounds(simulator)
        ee = ChainEndEffector.of_field(model.field, radius, torch.stack([lo, hi], 1), activation,
                                       float(estimate["threshold"]), int(chain["resolution"]))
        res = follow_chain(ee, simulator, targets, relinearize=int(chain["relinearize"]), restarts=c["restarts"],
                           rest_weight=c["rest_weight"], retry_tolerance=chain.get("retry_tolerance"),
                           generator=generator)
    elif method == "farthest":
        ee = SoftEndEffector(model.field, radius, activation=activation, **estimate)
        res = follow_trajectory(ee, simulator, targets, steps=c["steps"], first_steps=c["first_steps"], lr=c["lr"],
                                restarts=c["restarts"], rest_weight=c["rest_weight"], generator=generator)
    else:
        raise ValueError(f"estimate.method must be chain or farthest, got {method!r}")
    follow_s = time.perf_counter() - started
    floor = ik_floor(simulator, targets, restarts=c["floor_restarts"],
                     generator=torch.Generator().manual_seed(int(c["seed"]) + 1))
    metrics = {
        "task/trajectory_error_m": res["error_mean"],
        "task/trajectory_error_max_m": res["error_max"],
        "task/trajectory_floor_m": floor["error_mean"],
        "task/trajectory_floor_max_m": floor["error_max"],
        "task/trajectory_model_error_m": float(res["model_error"].mean()),
        "task/trajectory_valid_frac": float(res["valid"].float().mean()),
        "task/trajectory_s": follow_s,
        "task/trajectory_n_waypoints": len(targets),
    }
    arrays = {"targets": targets, "achieved": res["achieved"], "predicted": res["predicted"],
              "floor": floor["achieved"], "error": res["error"], "q": res["q"]}
    return metrics, arrays


def run_damage(model, intact_dm, damaged_dm, cfg) -> tuple[dict, dict]:
    """Detect and recover from damage: ``model`` learned ``intact_dm``'s arm; ``damaged_dm`` is the damaged one.

    Detection calibrates on ``intact_dm``'s val split, then streams its test split and ``damaged_dm``'s val
    split; recovery fine-tunes on ``damaged_dm``'s train split and scores on its test split (set the splits'
    sizes from ``cfg``, as ``datamodules_for`` does). Returns (flat ``task/...`` metrics, arrays).
    """
    c = _plain(cfg)
    d, r = c["detect"], c["recover"]
    model.eval()
    det = detect_damage(model, intact_dm.loader("val"), intact_dm.loader("test"), damaged_dm.loader("val"),
                        k=float(d["k"]), window=int(d["window"]), metric=str(d.get("metric", "mse")))
    rec = recover(model, damaged_dm.dataset("train"), damaged_dm.loader("test"), frames=list(r["frames"]),
                  max_steps=int(r["max_steps"]), batch_size=int(r["batch_size"]), lr=float(r["lr"]),
                  lr_final=float(r["lr_final"]), seed=int(c["seed"]))
    metrics = {
        "task/damage_variant": str(damaged_dm.variant),
        "task/damage_detected": float(det["detected"]),
        "task/damage_detect_delay_frames": det["delay_frames"],
        "task/damage_false_alarm_rate": det["false_alarm_rate"],
        "task/damage_threshold": det["threshold"],
        "task/damage_intact_error": float(det["intact_errors"].mean()),
        "task/damage_damaged_error": float(det["damaged_errors"].mean()),
        "task/damage_mse_before": rec["mse_before"],
    }
    for n in rec["mse_after"]:
        metrics[f"task/damage_mse_after_{n}"] = rec["mse_after"][n]
        metrics[f"task/damage_recover_s_{n}"] = rec["recover_s"][n]
        metrics[f"task/damage_nn_mse_{n}"] = rec["nn_mse"][n]
    return metrics, {"detection": det, "recovery": rec}



def datamodule_for(run_cfg: DictConfig, variant: str, n_train: int, n_val: int, n_test: int,
                   cache_dir: str | None = None):
    """The checkpoint's data, background and noise for ``variant``, with these split sizes."""
    cfg = run_cfg.copy()
    cfg.data.update(variant=variant, n_train=n_train, n_val=n_val, n_test=n_test, progress=False)
    if cache_dir is not None:
        cfg.data.cache_dir = str(cache_dir)
    dm = build_datamodule(cfg)
    dm.setup()
    return dm


def run_task(task: str, model, run_cfg: DictConfig, cfg: DictConfig, out_dir: Path,
             simulator=None) -> tuple[dict, Path]:
    """Run ``task`` (configured by ``cfg``, from :func:`task_config`) on ``model``, a self-model trained by the
    run of ``run_cfg``; writes ``task_<task>.json`` and its figure into ``out_dir``. ``simulator``: the run's
    own arm, if the caller has one (else made here for the trajectory)."""
    out_dir = Path(out_dir)
    variant = str(run_cfg.data.variant)
    if task == "trajectory":
        if simulator is None:
            simulator = datamodule_for(run_cfg, variant, 1, 1, 1, cfg.cache_dir).simulator
        metrics, arrays = run_trajectory(model, simulator, cfg)
        trajectory_figure(arrays, out_dir / "task_trajectory.png")
        name = "task_trajectory.json"
    else:
        d, r = cfg.detect, cfg.recover
        intact = datamodule_for(run_cfg, variant, 1, int(d.n_calibration), int(d.n_intact), cfg.cache_dir)
        damaged = datamodule_for(run_cfg, str(cfg.variant), max(int(n) for n in r.frames), int(d.n_damaged),
                                 int(cfg.n_test), cfg.cache_dir)
        metrics, arrays = run_damage(model, intact, damaged, cfg)
        damage_figure(arrays, out_dir / f"task_damage_{cfg.variant}.png")
        name = f"task_damage_{cfg.variant}.json"
    atomic_write_json(out_dir / name, metrics)
    return metrics, out_dir / name



def run_configured_tasks(model, run_cfg: DictConfig, out_dir: Path, simulator=None) -> dict:
    """Run the tasks of :func:`tasks_for_run` on the freshly trained ``model``; their ``task/...`` metrics.

    ``tasks.<task>`` holds overrides of ``conf/task/<task>.yaml`` (e.g. ``tasks.trajectory.steps=20``). A task
    that fails leaves the run's own scores intact: its error goes into ``task/<task>_error``.
    """
    configs = configured_task_configs(run_cfg)
    if not configs:
        return {}
    resolved = OmegaConf.create(OmegaConf.to_container(run_cfg, resolve=True))
    metrics: dict = {}
    for task, cfg in configs.items():
        model.eval()
        try:
            task_metrics, _ = run_task(task, model, resolved, cfg, out_dir, simulator=simulator)
        except (ValueError, RuntimeError) as err:
            print(f"task {task} failed: {err}", file=sys.stderr)
            task_metrics = {f"task/{task}_error": f"{type(err).__name__}: {err}"}
        metrics.update(task_metrics)
    return metrics

"""The downstream tasks end to end, and their command.

    python -m selfmodel.tasks trajectory ckpt_path=RUN/checkpoints/last.ckpt [key=value ...]
    python -m selfmodel.tasks damage ckpt_path=RUN/checkpoints/last.ckpt variant=short_link [key=value ...]

``key=value`` overrides ``conf/task/<task>.yaml`` (dotted keys, e.g. ``spiral.radius=0.04``,
``recover.frames=[10,100]``); ``out_dir=`` (default: the checkpoint's run directory) and ``cache_dir=`` (default:
the checkpoint's own render cache) are accepted too. Each task writes ``task_<task>.json`` (flat ``task/...``
keys; damage: ``task_damage_<variant>.json``) and a figure beside it. ``run_trajectory`` and ``run_damage`` are
what a sweep calls with a model it already holds.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from selfmodel.io import atomic_write, atomic_write_json
from selfmodel.tasks.damage import detect_damage, recover
from selfmodel.tasks.trajectory import SoftEndEffector, follow_trajectory, ik_floor, spiral

TASK_CONF = Path(__file__).resolve().parents[2] / "conf" / "task"
TASKS = ("trajectory", "damage")


def _plain(cfg) -> dict:
    return OmegaConf.to_container(cfg, resolve=True) if isinstance(cfg, DictConfig) else dict(cfg)


def task_config(task: str, overrides: list[str] = (), values: dict | None = None) -> DictConfig:
    """``conf/task/<task>.yaml`` with nested ``values`` then ``key=value`` overrides merged in; unknown keys
    are refused."""
    if task not in TASKS:
        raise ValueError(f"unknown task {task!r}; allowed: {', '.join(TASKS)}")
    base = OmegaConf.load(TASK_CONF / f"{task}.yaml")
    base.merge_with({"ckpt_path": None, "out_dir": None, "cache_dir": None})
    OmegaConf.set_struct(base, True)
    for item in overrides:
        if "=" not in item:
            raise ValueError(f"argument {item!r} is not key=value")
    try:
        if values:
            base = OmegaConf.merge(base, OmegaConf.create(values))
        return OmegaConf.merge(base, OmegaConf.from_dotlist(list(overrides)))
    except OmegaConfBaseException as err:
        raise ValueError(f"bad override for task {task}: {str(err).splitlines()[0]}") from None


# -- the tasks on a model in hand ------------------------------------------------------------------------
def run_trajectory(model, simulator, cfg) -> tuple[dict, dict]:
    """Follow the configured spiral with ``model`` (an FFKSMModule) on ``simulator``'s arm.

    Returns (flat ``task/...`` metrics, arrays: targets, achieved, predicted, floor (T, 3), error (T,), q (T, 4)).
    """
    c = _plain(cfg)
    started = time.perf_counter()
    targets = spiral(**{**c["spiral"], "centre": tuple(c["spiral"]["centre"])})
    activation = getattr(getattr(model, "renderer", None), "activation", "relu")
    ee = SoftEndEffector(model.field, float(simulator.workspace[1]), activation=activation, **c["estimate"])
    res = follow_trajectory(ee, simulator, targets, steps=c["steps"], first_steps=c["first_steps"], lr=c["lr"],
                            restarts=c["restarts"], rest_weight=c["rest_weight"],
                            generator=torch.Generator().manual_seed(int(c["seed"])))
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


# -- figures ---------------------------------------------------------------------------------------------
def _save(fig, path: Path) -> None:
    import matplotlib.pyplot as plt

    atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=110, bbox_inches="tight"))
    plt.close(fig)


def trajectory_figure(arrays: dict, path: Path) -> None:
    """Target path, the true path the self-model's joint angles give, its own estimate, the IK floor; and the
    tracking error per waypoint."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(11, 4.2))
    fig.subplots_adjust(wspace=0.35)
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    for key, style, label in (("floor", "tab:green", "IK floor"), ("targets", "k--", "target"),
                              ("achieved", "tab:red", "achieved (true arm)"),
                              ("predicted", "tab:blue", "self-model estimate")):
        pts = arrays[key].numpy()
        if key == "targets":
            ax.plot(*pts.T, style, label=label, lw=1)
        elif key == "floor":
            ax.plot(*pts.T, "-", color=style, label=label, lw=1)
        else:
            ax.plot(*pts.T, "o-", color=style, label=label, ms=2, lw=1)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.legend(fontsize=7, loc="upper left")
    ax2 = fig.add_subplot(1, 2, 2)
    ax2.plot(1000 * arrays["error"].numpy(), "o-", ms=3, color="tab:red", label="achieved vs target")
    floor_err = (arrays["floor"] - arrays["targets"]).norm(dim=1)
    ax2.plot(1000 * floor_err.numpy(), "-", color="tab:green", label="IK floor")
    ax2.set_xlabel("waypoint")
    ax2.set_ylabel("tracking error (mm)")
    ax2.legend(fontsize=8)
    _save(fig, path)


def damage_figure(arrays: dict, path: Path) -> None:
    """Left: the error stream across the switch with the threshold; right: test MSE against new frames."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    det, rec = arrays["detection"], arrays["recovery"]
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(10, 3.8))
    stream = torch.cat([det["intact_errors"], det["damaged_errors"]]).numpy()
    n_i = len(det["intact_errors"])
    ax.plot(stream, "o", ms=3, color="0.5", label="per-frame error")
    window = len(stream) - len(det["alarms"]) + 1
    means = torch.as_tensor(stream).unfold(0, window, 1).mean(1).numpy()
    ax.plot(range(window - 1, len(stream)), means, "-", color="tab:blue", label=f"mean of {window}")
    ax.axhline(det["threshold"], color="tab:red", ls="--", label="threshold")
    ax.axvline(n_i - 0.5, color="k", lw=1, label="damage")
    ax.set_xlabel("frame")
    ax.set_ylabel("mask MSE vs pipeline mask")
    ax.legend(fontsize=7)
    ns = sorted(rec["mse_after"])
    ax2.plot(ns, [rec["mse_after"][n] for n in ns], "o-", color="tab:red", label="fine-tuned self-model")
    ax2.plot(ns, [rec["nn_mse"][n] for n in ns], "s--", color="tab:gray", label="NN on the same frames")
    ax2.axhline(rec["mse_before"], color="k", ls=":", label="before fine-tuning")
    ax2.set_xscale("log")
    ax2.set_xlabel("new frames")
    ax2.set_ylabel("test mask MSE (damaged)")
    ax2.legend(fontsize=7)
    _save(fig, path)


# -- from a checkpoint -----------------------------------------------------------------------------------
def load_checkpoint_config(ckpt_path: str | Path) -> tuple[dict, DictConfig]:
    from selfmodel.runner import load_checkpoint

    ckpt = load_checkpoint(ckpt_path, "ffksm")
    return ckpt, OmegaConf.create(ckpt["selfmodel"]["config"])


def datamodule_for(run_cfg: DictConfig, variant: str, n_train: int, n_val: int, n_test: int,
                   cache_dir: str | None = None):
    """The checkpoint's data, background and noise for ``variant``, with these split sizes."""
    from selfmodel.runner import build_datamodule

    cfg = run_cfg.copy()
    cfg.data.update(variant=variant, n_train=n_train, n_val=n_val, n_test=n_test, progress=False)
    if cache_dir is not None:
        cfg.data.cache_dir = str(cache_dir)
    dm = build_datamodule(cfg)
    dm.setup()
    return dm


def default_out_dir(ckpt_path: str | Path) -> Path:
    p = Path(ckpt_path).resolve().parent
    return p.parent if p.name == "checkpoints" else p


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        if not argv or argv[0] not in TASKS:
            raise ValueError(f"usage: python -m selfmodel.tasks {{{'|'.join(TASKS)}}} ckpt_path=PATH [key=value ...]"
                             f"; got {argv[:1]}")
        task, cfg = argv[0], task_config(argv[0], argv[1:])
        if cfg.ckpt_path is None:
            raise ValueError(f"task {task} needs ckpt_path=PATH (a checkpoint written by train.py)")
        metrics, out = _run_from_checkpoint(task, cfg)
    except (ValueError, FileNotFoundError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print("\n".join(f"{k}: {v}" for k, v in metrics.items()))
    print(f"written: {out}")
    return 0


def _run_from_checkpoint(task: str, cfg: DictConfig) -> tuple[dict, Path]:
    from selfmodel.ffksm.build import build_ffksm
    ckpt, run_cfg = load_checkpoint_config(cfg.ckpt_path)
    out_dir = Path(cfg.out_dir) if cfg.out_dir else default_out_dir(cfg.ckpt_path)
    dm = datamodule_for(run_cfg, str(run_cfg.data.variant), 1, 1, 1, cfg.cache_dir)
    model = build_ffksm(run_cfg, dm, trained=ckpt).eval()
    return run_task(task, model, run_cfg, cfg, out_dir, simulator=dm.simulator)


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


# -- the tasks of a training run (train.py tasks.run=[...]) -------------------------------------------------
def _names(value) -> list[str]:
    """A list option given as a list, or as one bare name on the command line (``tasks.run=trajectory``)."""
    if value is None:
        return []
    return [str(value)] if isinstance(value, str) else [str(v) for v in value]


def tasks_for_run(run_cfg: DictConfig) -> list[str]:
    """The tasks ``run_cfg.tasks`` asks for in this run: ``tasks.run``, unless ``tasks.corruptions`` lists the
    grid cells (``corruption=`` options) to run them in and this run is not one of them."""
    node = run_cfg.get("tasks") or {}
    names = _names(node.get("run"))
    unknown = [t for t in names if t not in TASKS]
    if unknown:
        raise ValueError(f"tasks.run names unknown task(s) {unknown}; allowed: {', '.join(TASKS)}")
    if not names or node.get("corruptions") is None:
        return names
    cell = run_cfg.get("corruption_name")
    if cell is None:
        raise ValueError(
            "tasks.corruptions selects grid cells by their corruption= preset, but this run has none (its "
            "noise was given directly); use corruption=NAME (conf/corruption/) or tasks.corruptions=null"
        )
    return names if str(cell) in _names(node.get("corruptions")) else []


def configured_task_configs(run_cfg: DictConfig) -> dict[str, DictConfig]:
    """Each task of :func:`tasks_for_run` with its settings: ``conf/task/<task>.yaml`` and ``tasks.<task>``.

    Called before training as well, so a bad task name or key fails before the fit, not after it.
    """
    resolved = OmegaConf.to_container(run_cfg.get("tasks") or {}, resolve=True)
    return {t: task_config(t, values=resolved.get(t) or None) for t in tasks_for_run(run_cfg)}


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

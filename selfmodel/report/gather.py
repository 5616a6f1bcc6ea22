"""Gather a Hydra sweep into one table: one row per job, its axes (what was varied) and every metric it wrote.

A job folder is any folder under the sweep that holds ``config_resolved.yaml`` or ``.hydra/`` (Hydra writes
``.hydra/`` before the job starts); folders are searched recursively, so a folder holding several multirun
dates works too. A job's status is ``ok`` (``metrics.json``), ``failed`` (``error.json``; when both exist
the newer file wins, since a re-run of a sweep fills failed jobs in place) or ``missing`` (neither: still
running, or killed).

A job's per-pose test errors (``test_per_pose.csv``, :mod:`selfmodel.ffksm.per_pose`), which the report's intervals
are bootstrapped from, are kept in ``df.attrs["per_pose"]`` ({job: {column: array}}) and the sweep folder in
``df.attrs["sweep_dir"]`` (the report's mask grids read each job's ``test_examples.npz`` from there).

Axes come from the job's command-line overrides first (``.hydra/overrides.yaml``), then from Hydra's record
of the chosen config group options (``.hydra/hydra.yaml``), then from the config itself
(``config_resolved.yaml``, else ``.hydra/config.yaml``): the ``_target_`` class names the option when nothing
else does.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import pandas as pd
import yaml

from selfmodel.denoise.registry import option_of_class
from selfmodel.ffksm.per_pose import read_per_pose

AXES: tuple[str, ...] = (
    "model", "data", "variant", "pipeline", "background", "camera", "noise", "level", "denoise", "segment", "seed",
)
STATUSES: tuple[str, ...] = ("ok", "failed", "missing")
INFO: tuple[str, ...] = ("job", "status", "error", "error_type", "experiment", "overrides")

# ``_target_`` class name -> config group option, for jobs whose option is recorded nowhere else.
OPTION_OF_CLASS: dict[str, dict[str, str]] = {
    "noise": {"NoCorruption": "none", "GaussianBlur": "blur", "SaltAndPepper": "sp", "GaussianNoise": "gauss",
              "RandomCorruption": "random"},
    "background": {"WhiteBackground": "white", "ProceduralBackground": "clutter",
                   "ImageFolderBackground": "images", "SamplePhotoBackground": "photos", "SceneBackground": "scene"},
    "denoise": option_of_class(),  # the one registry of denoiser names (selfmodel.denoise.registry)
    "segment": {"ColorThresholdSegmenter": "color", "LearnedSegmenter": "learned", "recording_segmenter": "recording"},
    "data": {"SimDataModule": "sim", "RecordedDataModule": "recorded", "NpzDataModule": "npz",
             "LabelledDataModule": "labelled"},
}
# The background options rendered as 3-D scenes (a scene job's camera is an axis of its own).
SCENE_BACKGROUNDS: tuple[str, ...] = ("scene", "scene_recording")
# The config key of each corruption's level (paper units: blur sigma in px, sp p, gauss sigma in 0-255).
LEVEL_KEY: dict[str, str] = {"blur": "sigma", "sp": "p", "gauss": "sigma"}


class PerPose(dict):
    """{job: {column: per-pose values}}, kept in ``df.attrs["per_pose"]``: read, never changed, so every frame
    derived from the gathered one shares it instead of copying it (pandas deep-copies ``attrs`` on each filter)."""

    def __deepcopy__(self, memo: dict) -> PerPose:
        return self


def _load_yaml(path: Path) -> Any:
    try:
        with open(path, encoding="utf-8") as f:
            return yaml.safe_load(f)
    except (OSError, yaml.YAMLError):
        return None


def _load_json(path: Path) -> tuple[dict | None, str | None]:
    try:
        with open(path, encoding="utf-8") as f:
            obj = json.load(f)
    except (OSError, ValueError) as err:
        return None, f"{path.name} unreadable ({type(err).__name__}: {err})"
    if not isinstance(obj, dict):
        return None, f"{path.name} holds a {type(obj).__name__}, not an object"
    return obj, None


def _is_job_dir(path: Path) -> bool:
    return (path / "config_resolved.yaml").is_file() or (path / ".hydra").is_dir()


def find_job_dirs(root: Path) -> list[Path]:
    """Every job folder under ``root`` (``root`` itself when it is a single run), sorted by path."""
    jobs = []
    for dirpath, dirnames, _ in os.walk(root):
        here = Path(dirpath)
        if _is_job_dir(here):
            jobs.append(here)
            dirnames.clear()  # a job's own subfolders (checkpoints, logs) hold no further jobs
            continue
        dirnames[:] = sorted(d for d in dirnames if not d.startswith("."))
    return sorted(jobs)


def parse_overrides(items: Any) -> dict[str, str]:
    """``["noise=sp", "+x.y=1", "~z"]`` -> ``{"noise": "sp", "x.y": "1"}`` (deletions dropped)."""
    out: dict[str, str] = {}
    for item in items if isinstance(items, list) else []:
        key, sep, value = str(item).partition("=")
        key = key.lstrip("+")
        if sep and not key.startswith("~"):
            out[key] = value
    return out


def _node(cfg: Any, dotted: str) -> Any:
    for part in dotted.split("."):
        if not isinstance(cfg, dict) or part not in cfg:
            return None
        cfg = cfg[part]
    return cfg


def _option_from_config(group: str, node: Any) -> str | None:
    """The config group option a node came from, named by its ``_target_`` class."""
    if node is None:
        return "none" if group in ("noise", "denoise") else None
    target = node.get("_target_") if isinstance(node, dict) else None
    if not target:
        return None
    cls = str(target).rsplit(".", 1)[-1]
    return OPTION_OF_CLASS.get(group, {}).get(cls, cls.lower())


def _float(value: Any) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


def _scalar(value: Any) -> Any:
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    return json.dumps(value)


def flatten_metrics(obj: dict, prefix: str = "") -> dict[str, Any]:
    """Nested dicts joined with ``/``; lists kept as JSON text."""
    flat: dict[str, Any] = {}
    for key, value in obj.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            flat.update(flatten_metrics(value, f"{name}/"))
        else:
            flat[name] = _scalar(value)
    return flat


def _scene_camera(overrides: dict[str, str], cfg: dict) -> str:
    """``background.camera_jitter`` of a scene job: the override, the resolved value, or (a config saved with
    its interpolation) what that interpolation gives, the model's ``scene_camera`` else ``none``."""
    if "background.camera_jitter" in overrides:
        return overrides["background.camera_jitter"]
    value = _node(cfg, "background.camera_jitter")
    if isinstance(value, str) and not value.startswith("${"):
        return value
    return str(overrides.get("model.scene_camera") or _node(cfg, "model.scene_camera") or "none")


def job_axes(overrides: dict[str, str], choices: dict, cfg: dict) -> dict[str, Any]:
    """The axes of one job from its overrides, Hydra's chosen options and its config (in that order)."""

    def option(group: str) -> str | None:
        if group in overrides:
            return overrides[group]
        chosen = choices.get(group)
        if chosen not in (None, "null"):
            return str(chosen)
        return _option_from_config(group, _node(cfg, group))

    axes: dict[str, Any] = {g: option(g) for g in ("data", "background", "noise", "denoise", "segment")}
    axes["camera"] = _scene_camera(overrides, cfg) if axes["background"] in SCENE_BACKGROUNDS else None
    noise = axes["noise"]
    if noise == "none":
        axes["level"] = 0.0
    elif noise in LEVEL_KEY:
        key = f"noise.{LEVEL_KEY[noise]}"
        axes["level"] = _float(overrides[key] if key in overrides else _node(cfg, key))
    else:
        axes["level"] = math.nan
    axes["model"] = _node(cfg, "model.kind") or overrides.get("model") or choices.get("model")
    axes["variant"] = overrides.get("data.variant") or _node(cfg, "data.variant")
    seed = overrides.get("seed", _node(cfg, "seed"))
    axes["seed"] = int(seed) if str(seed).lstrip("-").isdigit() else seed
    pipeline = overrides.get("pipeline") or choices.get("pipeline") or _node(cfg, "pipeline_name")
    if pipeline in (None, "null", ""):
        pipeline = f"{axes['denoise'] or 'none'}+{axes['segment'] or '?'}"
    axes["pipeline"] = str(pipeline)
    experiment = overrides.get("experiment") or choices.get("experiment")
    axes["experiment"] = None if experiment in (None, "null") else str(experiment)
    return axes


def read_job(job_dir: Path, root: Path) -> dict[str, Any]:
    """One row: info, axes and metrics of the job in ``job_dir``."""
    hydra_dir = job_dir / ".hydra"
    override_list = _load_yaml(hydra_dir / "overrides.yaml") or []
    hydra_cfg = _load_yaml(hydra_dir / "hydra.yaml") or {}
    choices = _node(hydra_cfg, "hydra.runtime.choices") or {}
    cfg = _load_yaml(job_dir / "config_resolved.yaml")
    if not isinstance(cfg, dict):
        cfg = _load_yaml(hydra_dir / "config.yaml")
    cfg = cfg if isinstance(cfg, dict) else {}
    rel = job_dir.relative_to(root).as_posix()
    row: dict[str, Any] = {
        "job": rel if rel != "." else job_dir.name,
        "overrides": " ".join(str(o) for o in override_list) if isinstance(override_list, list) else "",
    }
    row.update(job_axes(parse_overrides(override_list), choices if isinstance(choices, dict) else {}, cfg))

    metrics_path, error_path = job_dir / "metrics.json", job_dir / "error.json"
    use_metrics = metrics_path.is_file() and (
        not error_path.is_file() or metrics_path.stat().st_mtime >= error_path.stat().st_mtime
    )
    row.update(status="missing", error=None, error_type=None)
    if use_metrics:
        metrics, problem = _load_json(metrics_path)
        if metrics is None:
            row.update(status="failed", error=problem, error_type="UnreadableMetrics")
        else:
            row["status"] = "ok"
            for key, value in flatten_metrics(metrics).items():
                row[key if key not in row else f"metrics/{key}"] = value
    elif error_path.is_file():
        err, problem = _load_json(error_path)
        err = err or {"error": problem, "type": "UnreadableError"}
        first_line = str(err.get("error", "")).strip().splitlines()
        row.update(status="failed", error=first_line[0] if first_line else "", error_type=err.get("type"))
    return row


def _check_sweep_dir(path: Path) -> None:
    expected = ("a Hydra sweep folder from `python train.py -m ...` "
                "(job folders with config_resolved.yaml or .hydra/)")
    if not path.exists():
        raise FileNotFoundError(f"sweep directory not found: {path}; expected {expected}")
    if not path.is_dir():
        raise ValueError(f"{path} is a file, not a sweep directory; expected {expected}")
    if not any(path.iterdir()):
        raise ValueError(f"sweep directory {path} is empty; expected {expected}")


def gather(sweep_dir: str | os.PathLike) -> pd.DataFrame:
    """One row per job under ``sweep_dir``.

    Columns: ``job`` (path relative to ``sweep_dir``), ``status`` (ok | failed | missing), ``error``,
    ``error_type``, the axes ``model, data, variant, pipeline, background, camera, noise, level, denoise,
    segment, seed``, ``experiment``, ``overrides`` (the job's command line), then every metric of its ``metrics.json``
    under its own key (``test/mask_mse``, ...), NaN where a job lacks it. ``noise`` is none | blur | sp |
    gauss | random (or the option's name), ``level`` its strength in the paper's units (0 for none, NaN for
    random). ``camera`` is a scene job's ``background.camera_jitter`` (per_frame | fixed | none), None for
    every other background. ``pipeline`` is the ``pipeline=`` option or the config's ``pipeline_name``, else
    ``"<denoise>+<segment>"``.

    Raises FileNotFoundError for a missing path and ValueError for a file, an empty folder, or a folder that
    holds no job.
    """
    root = Path(sweep_dir)
    _check_sweep_dir(root)
    jobs = find_job_dirs(root)
    if not jobs:
        raise ValueError(
            f"{root} is not a sweep: no job folder (with config_resolved.yaml or .hydra/) anywhere under it; "
            "expected the output folder of `python train.py -m ...`"
        )
    df = pd.DataFrame([read_job(job, root) for job in jobs])
    first = [c for c in (*INFO[:4], *AXES, *INFO[4:]) if c in df.columns]
    rest = sorted(c for c in df.columns if c not in first)
    df = df[first + rest].reset_index(drop=True)
    per_pose = PerPose()
    for job, status in zip(df["job"], df["status"], strict=True):
        columns = read_per_pose(job_folder(root, job)) if status == "ok" else None
        if columns is not None:
            per_pose[job] = columns
    df.attrs["per_pose"] = per_pose
    df.attrs["sweep_dir"] = str(root)
    return df


def job_folder(root: str | os.PathLike, job: str) -> Path:
    """The folder of the job named ``job`` (its ``job`` column) in the sweep at ``root``."""
    root = Path(root)
    return root if _is_job_dir(root) and job == root.name else root / job

"""A run's folder: which config a folder holds (by content, not by location), who may write into it, and the
strict-JSON results written there.

Identity. Two runs are the same run when their resolved configs are equal after every location is taken out:
the ``paths`` node goes, and every string that starts with one of its values (the run folder, the render cache:
``logger.csv.save_dir``, ``data.cache_dir``, ...) is replaced by the ``${paths.<name>}`` it came from. So a run or
sweep folder that was moved or copied elsewhere, or onto another machine, is recognised as the run it holds.

Claims. A folder that holds a run's results (``metrics.json``) or checkpoints is never written by a run of
another config: :func:`claim` refuses with one line naming the first differing settings (choose another
``hydra.run.dir``, or delete the folder). A folder that holds only a failed run's record (no results, no
checkpoint) is free. Nothing is written before the config was checked and the folder claimed, and the run's
record (``config_resolved.yaml`` and Hydra's ``.hydra/``, which Hydra itself is told not to write:
``hydra.output_subdir: null``) is written by :func:`write_run_config` only when the run has been built, so a run
that fails on a bad value leaves a folder exactly as it found it.

Results. ``metrics.json`` is strict JSON: a value that is not a finite number becomes ``null``, with the reason
in the sibling key ``<key>/undefined``.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any

import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from selfmodel.base.atomic import atomic_write_text

CONFIG_FILE = RESOLVED = "config_resolved.yaml"
METRICS_FILE = "metrics.json"
UNDEFINED_SUFFIX = "/undefined"


def _replace_locations(value: Any, locations: list[tuple[str, str]]) -> Any:
    if isinstance(value, dict):
        return {k: _replace_locations(v, locations) for k, v in value.items()}
    if isinstance(value, list):
        return [_replace_locations(v, locations) for v in value]
    if isinstance(value, str):
        for name, root in locations:
            if value == root or value.startswith(root.rstrip("/") + "/"):
                return "${paths." + name + "}" + value[len(root.rstrip("/")):]
    return value


def identity(resolved: dict) -> dict:
    """The location-free content of a resolved config (see the module docstring)."""
    paths = resolved.get("paths") or {}
    # the longest roots first, so a cache inside the run folder is named by the cache's key
    locations = sorted(((str(k), str(v)) for k, v in paths.items() if isinstance(v, str) and v),
                       key=lambda kv: -len(kv[1]))
    return _replace_locations({k: v for k, v in resolved.items() if k != "paths"}, locations)


def config_identity(cfg: DictConfig) -> dict:
    return identity(OmegaConf.to_container(cfg, resolve=True))


def folder_identity(out_dir: Path) -> dict | None:
    """The identity of the run recorded in ``out_dir`` (None when none is, or the record is unreadable)."""
    path = Path(out_dir) / RESOLVED
    if not path.is_file():
        return None
    try:
        saved = OmegaConf.to_container(OmegaConf.load(path), resolve=False)
    except Exception:  # noqa: BLE001 - an unreadable record identifies no run
        return None
    return identity(saved) if isinstance(saved, dict) else None


def same_run(cfg: DictConfig, out_dir: Path) -> bool:
    """True when ``out_dir`` holds a run of exactly ``cfg``'s content, wherever either folder is."""
    held = folder_identity(out_dir)
    return held is not None and held == config_identity(cfg)


same_run_config = same_run  # the name the runner and the sweep skip use


def _flat(d: Any, prefix: str = "") -> dict:
    if not isinstance(d, dict):
        return {prefix.rstrip("."): d}
    out: dict = {}
    for k, v in d.items():
        out.update(_flat(v, f"{prefix}{k}."))
    return out


def differences(a: dict, b: dict, limit: int = 3) -> str:
    """``key: old -> new`` for the first ``limit`` differing dotted keys of two identities."""
    fa, fb = _flat(a), _flat(b)
    keys = [k for k in sorted(set(fa) | set(fb)) if fa.get(k) != fb.get(k)]
    said = ", ".join(f"{k}: {fa.get(k)!r} -> {fb.get(k)!r}" for k in keys[:limit])
    return said + (f" (+{len(keys) - limit} more)" if len(keys) > limit else "")


def holds_results(out_dir: Path) -> bool:
    """Whether ``out_dir`` holds something a run produced: results or checkpoints."""
    out_dir = Path(out_dir)
    ckpts = out_dir / "checkpoints"
    return (out_dir / "metrics.json").is_file() or (ckpts.is_dir() and any(ckpts.glob("*.ckpt")))


class FolderInUseError(ValueError):
    """The run folder holds the results of a run of another config."""


def claim(cfg: DictConfig, out_dir: Path) -> None:
    """Refuse (one line) to run ``cfg`` in ``out_dir`` when the folder holds results of another config."""
    out_dir = Path(out_dir)
    if not holds_results(out_dir):
        return
    held = folder_identity(out_dir)
    ours = config_identity(cfg)
    if held == ours:
        return
    what = "another config" if held is None else f"another config ({differences(held, ours)})"
    raise FolderInUseError(
        f"{out_dir} holds the results of a run of {what}; nothing was written: run in another folder "
        "(hydra.run.dir=... or hydra.sweep.dir=...) or delete that one"
    )


def _hydra_record() -> dict[str, Any]:
    """Hydra's own job record (``.hydra/{config,hydra,overrides}.yaml``), when running under Hydra."""
    try:
        hydra_cfg = HydraConfig.get()
    except ValueError:  # not under Hydra (a test composing the config)
        return {}
    overrides = list(hydra_cfg.overrides.task) if hydra_cfg.get("overrides") is not None else []
    return {"hydra": OmegaConf.to_yaml(OmegaConf.create({"hydra": hydra_cfg})), "overrides":
            OmegaConf.to_yaml(OmegaConf.create(overrides)), "subdir": hydra_cfg.get("output_subdir")}


def write_run_config(cfg: DictConfig, out_dir: Path) -> dict:
    """Write ``config_resolved.yaml`` and Hydra's ``.hydra/`` record of the run; return the resolved config.

    Called once the run is built (config checked, folder claimed), so a failing run never rewrites them.
    Hydra's record goes where Hydra would have put it had ``hydra.output_subdir`` not been null (``.hydra``).
    """
    out_dir = Path(out_dir)
    resolved = OmegaConf.to_container(cfg, resolve=True)
    write_hydra_record(cfg, out_dir)
    atomic_write_text(out_dir / RESOLVED, OmegaConf.to_yaml(resolved))
    return resolved


def write_hydra_record(cfg: DictConfig, out_dir: Path) -> None:
    """Hydra's ``.hydra/{config,hydra,overrides}.yaml`` (nothing when not running under Hydra). Also written
    for a sweep job that failed, into a folder holding no results, so the report lists the failed job."""
    record = _hydra_record()
    if record:
        hydra_dir = Path(out_dir) / ".hydra"
        atomic_write_text(hydra_dir / "config.yaml", OmegaConf.to_yaml(cfg))
        atomic_write_text(hydra_dir / "hydra.yaml", record["hydra"])
        atomic_write_text(hydra_dir / "overrides.yaml", record["overrides"])


def _reason(value: float) -> str:
    if math.isnan(value):
        return "NaN: not defined for this run (e.g. no ground truth for it in this data, or nothing to average)"
    return f"{'+' if value > 0 else '-'}infinite (e.g. a ratio over zero, or an image identical to its reference)"


def strict_metrics(metrics: dict[str, Any]) -> dict[str, Any]:
    """``metrics`` with every non-finite number replaced by None and its reason under ``<key>/undefined``
    (a reason the producer set under that key is kept). Strict JSON has no NaN or Infinity."""
    out: dict[str, Any] = {}
    for key, value in metrics.items():
        if isinstance(value, float) and not math.isfinite(value):
            out[key] = None
            out.setdefault(key + UNDEFINED_SUFFIX, metrics.get(key + UNDEFINED_SUFFIX) or _reason(value))
        else:
            out[key] = value
    return out


def write_metrics(metrics: dict[str, Any], out_dir: Path, started: float | None = None) -> dict[str, Any]:
    """Numbers as floats, ``time/total_s`` since ``started`` (``time.time()``; none when None), written to
    ``metrics.json`` as strict JSON (see :func:`strict_metrics`); returns what was written."""
    metrics = {k: (float(v) if isinstance(v, (int, float, torch.Tensor)) else v) for k, v in metrics.items()}
    if started is not None:
        metrics["time/total_s"] = time.time() - started
    strict = strict_metrics(metrics)
    atomic_write_text(Path(out_dir) / METRICS_FILE,
                      json.dumps(strict, indent=2, sort_keys=True, allow_nan=False) + "\n")
    return strict

"""Shared body of the entry points: run, print the headline metrics, turn bad input into one clear line.

In a sweep (Hydra multirun) a job that fails writes ``error.json`` into its folder and the sweep goes on; a job
whose folder already holds ``metrics.json`` for the same resolved config is skipped, so re-running a sweep with
the same ``hydra.sweep.dir`` fills in only what is missing.
"""

from __future__ import annotations

import hashlib
import json
import sys
import traceback
from pathlib import Path

from omegaconf import DictConfig, OmegaConf
from rich.console import Console
from rich.table import Table

from selfmodel import runner
from selfmodel.atomic import atomic_write_json
from selfmodel.errors import USER_ERRORS, user_error
from selfmodel.run_folder import METRICS_FILE, same_run_config
from selfmodel.terminal import configure_run_output


def job_dirname(override_dirname: str, max_len: int = 120) -> str:
    """A sweep job's folder name: its overrides when short, else a stable hash of them (file names are
    limited to 255 bytes; .hydra/overrides.yaml in the folder always lists the overrides in full)."""
    if override_dirname and len(override_dirname) <= max_len and "/" not in override_dirname:
        return override_dirname
    return "job-" + hashlib.sha1(override_dirname.encode()).hexdigest()[:12]


if not OmegaConf.has_resolver("job_dirname"):
    OmegaConf.register_new_resolver("job_dirname", job_dirname)

HEADLINE = (
    "test/mask_mse",
    "test/nn_mask_mse",
    "test/random_mask_mse",
    "test/mask_mse_ratio_nn",
    "test/iou",
    "test/f1",
    "test/psnr",
    "test/boundary_f1",
    "test/chamfer_l2",
    "test/ee_error_m",
)


def print_metrics(metrics: dict, out_dir: str) -> None:
    table = Table(title=f"results ({out_dir}/metrics.json)")
    table.add_column("metric")
    table.add_column("value", justify="right")
    keys = [k for k in HEADLINE if k in metrics] or sorted(k for k in metrics if k.startswith("test/"))
    for k in keys:
        table.add_row(k, f"{metrics[k]:.5g}")
    Console().print(table)


def finished_metrics(cfg: DictConfig, out_dir: Path) -> dict | None:
    """The metrics of an earlier run of exactly this config in ``out_dir``, if it finished."""
    metrics = out_dir / METRICS_FILE
    if not (metrics.is_file() and same_run_config(cfg, out_dir)):
        return None
    return json.loads(metrics.read_text())


def run_entry(command: str, cfg: DictConfig, in_sweep: bool = False) -> float | None:
    """Run ``train`` or ``evaluate``.

    Outside a sweep, user errors end the process with one line and exit code 2. In a sweep every failure is
    recorded in the job's ``error.json`` and the next job runs.
    """
    configure_run_output()
    out_dir = Path(cfg.paths.output_dir)
    if in_sweep and (done := finished_metrics(cfg, out_dir)) is not None:
        print(f"{out_dir}: already finished, skipped")
        return _objective(cfg, done)
    try:
        metrics = getattr(runner, command)(cfg)
    except Exception as err:  # noqa: BLE001 - sorted below into user errors, sweep records and real bugs
        cause = user_error(err)
        if in_sweep:
            atomic_write_json(
                out_dir / "error.json",
                {
                    "type": type(cause or err).__name__,
                    "error": str(cause or err),
                    "traceback": traceback.format_exc(),
                },
            )
            print(
                f"error in {out_dir}: {cause or err} (recorded in error.json; the sweep goes on)",
                file=sys.stderr,
            )
            return None
        if cause is None:
            raise
        print(f"error: {cause}", file=sys.stderr)
        sys.exit(2)
    (out_dir / "error.json").unlink(missing_ok=True)
    print_metrics(metrics, cfg.paths.output_dir)
    return _objective(cfg, metrics)


def _objective(cfg: DictConfig, metrics: dict) -> float | None:
    value = metrics.get(cfg.get("optimized_metric") or "test/mask_mse")
    return float(value) if isinstance(value, (int, float)) else None


# ``user_error`` and ``USER_ERRORS`` live in :mod:`selfmodel.errors` (a leaf every layer may import).
__all__ = ["USER_ERRORS", "job_dirname", "print_metrics", "run_entry", "user_error"]

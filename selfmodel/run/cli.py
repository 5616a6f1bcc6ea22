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
from collections.abc import Callable
from pathlib import Path

from omegaconf import DictConfig, OmegaConf
from rich.console import Console
from rich.table import Table

from selfmodel.base.atomic import atomic_write_json
from selfmodel.base.errors import USER_ERRORS, user_error
from selfmodel.config.preflight import preflight  # noqa: F401 - the entry points' check, re-exported
from selfmodel.run.folder import METRICS_FILE, FolderInUseError, holds_results, same_run, write_hydra_record
from selfmodel.run.sweep_status import record_failure
from selfmodel.run.terminal import configure_run_output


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
    "test/visible_mask_mse",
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
        value = metrics[k]
        table.add_row(k, f"{value:.5g}" if isinstance(value, (int, float)) else str(value))
    Console().print(table)


def finished_metrics(cfg: DictConfig, out_dir: Path) -> dict | None:
    """The metrics of an earlier run of exactly this config in ``out_dir``, if it finished (by content: a moved
    or copied folder counts, see ``selfmodel.run.folder``)."""
    metrics = out_dir / METRICS_FILE
    if not (metrics.is_file() and same_run(cfg, out_dir)):
        return None
    try:
        return json.loads(metrics.read_text())
    except ValueError:  # an unreadable result is no result: run the job again
        return None


def run_entry(run: Callable[[DictConfig], dict], cfg: DictConfig, in_sweep: bool = False) -> float | None:
    """Run ``run`` (:func:`selfmodel.run.train.train` or :func:`selfmodel.run.evaluate.evaluate`: each entry
    point imports its own, so scoring imports nothing of training).

    Outside a sweep, user errors end the process with one line and exit code 2. In a sweep every failure is
    recorded in the job's ``error.json`` and the next job runs.
    """
    configure_run_output()
    out_dir = Path(cfg.paths.output_dir)
    if in_sweep and (done := finished_metrics(cfg, out_dir)) is not None:
        print(f"{out_dir}: already finished, skipped")
        return _objective(cfg, done)
    try:
        metrics = run(cfg)
    except Exception as err:  # noqa: BLE001 - sorted below into user errors, sweep records and real bugs
        cause = user_error(err)
        if in_sweep:
            record_failure(out_dir, str(cause or err))  # the sweep's exit code counts it
            theirs = holds_results(out_dir) and not same_run(cfg, out_dir)
            if isinstance(cause, FolderInUseError) or theirs:  # that folder holds another run's results: leave it
                print(f"error: {cause or err} (the sweep goes on)", file=sys.stderr)
                return None
            write_hydra_record(cfg, out_dir)  # the report lists the failed job by its overrides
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


# ``user_error`` and ``USER_ERRORS`` live in :mod:`selfmodel.base.errors` (a leaf every layer may import).
__all__ = ["USER_ERRORS", "job_dirname", "print_metrics", "run_entry", "user_error"]

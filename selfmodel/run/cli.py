"""Shared body of the entry points: run, print the headline metrics, turn bad input into one clear line.

A run that did not finish never exits 0: a user's mistake or a file the run cannot write is one line and exit
code 2 (:func:`selfmodel.base.errors.user_message`); a training stopped by a signal is one line and 128 + the
signal's number (:class:`selfmodel.training.interrupt.TrainingInterrupted`; 130 for Ctrl-C outside the fit); a
``SystemExit`` without an error code from inside the run (a library's) is a failure too. A finished run run again
does nothing and exits 0 (:func:`selfmodel.run.common.run_folder`).

In a sweep (Hydra multirun) a job that fails writes ``error.json`` into its folder and the sweep goes on; a job
whose folder already holds ``metrics.json`` for the same resolved config is skipped, so re-running a sweep with
the same ``hydra.sweep.dir`` fills in only what is missing. A job stopped by a signal stops the whole sweep when
its jobs run in this process (the basic launcher, joblib with one job: the signal was for the process); in a
launcher's worker, the sweep goes on and counts it as failed.
"""

from __future__ import annotations

import hashlib
import os
import signal
import sys
import traceback
from collections.abc import Callable
from pathlib import Path

from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf
from rich.console import Console
from rich.table import Table

from selfmodel.base.atomic import atomic_write_json
from selfmodel.base.errors import USER_ERRORS, TrainingInterrupted, user_error, user_message
from selfmodel.config.preflight import preflight
from selfmodel.run.folder import FolderInUseError, holds_results, same_run, write_hydra_record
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


class RunEndedEarlyError(RuntimeError):
    """The run ended before it finished without saying why (a ``SystemExit`` with no error code inside it)."""


#: the entry point's process id, set before Hydra starts: a sweep job compares it with its own process
LAUNCHER_PID_ENV = "SELFMODEL_LAUNCHER_PID"


def start_entry_point(config_name: str) -> None:
    """What the entry points do before Hydra starts: check the overrides (a bad one: one line and exit 2, before
    Hydra's own report) and mark this process as the launcher, so that a sweep job can tell whether it runs in
    it (the basic launcher, or joblib with one job) or in a worker (:func:`_jobs_in_this_process`)."""
    preflight(config_name)
    os.environ[LAUNCHER_PID_ENV] = str(os.getpid())


def _jobs_in_this_process() -> bool:
    """Whether the sweep's jobs run one after another in the launcher's own process: the process the entry
    point marked (:func:`start_entry_point`), else Hydra's basic launcher."""
    marked = os.environ.get(LAUNCHER_PID_ENV)
    if marked is not None:
        return marked == str(os.getpid())
    try:
        choices = HydraConfig.get().runtime.choices
    except ValueError:
        return True
    return choices.get("hydra/launcher") in (None, "basic")


def _record_job_failure(cfg: DictConfig, out_dir: Path, err: BaseException, message: str) -> bool:
    """Record a failed sweep job (its marker, and unless its folder holds another run's results, its
    ``error.json`` and Hydra's record); whether ``error.json`` was written."""
    record_failure(out_dir, message)  # the sweep's exit code counts it
    theirs = holds_results(out_dir) and not same_run(cfg, out_dir)
    if isinstance(err, FolderInUseError) or theirs:  # that folder holds another run's results: leave it
        return False
    write_hydra_record(cfg, out_dir)  # the report lists the failed job by its overrides
    atomic_write_json(out_dir / "error.json", {"type": type(err).__name__, "error": message,
                                               "traceback": traceback.format_exc()})
    return True


def run_entry(run: Callable[[DictConfig], dict], cfg: DictConfig, in_sweep: bool = False) -> float | None:
    """Run ``run`` (:func:`selfmodel.run.train.train` or :func:`selfmodel.run.evaluate.evaluate`: each entry
    point imports its own, so scoring imports nothing of training).

    Outside a sweep, user errors end the process with one line and exit code 2, a stopped training with one
    line and 128 + the signal's number. In a sweep every failure is recorded in the job's ``error.json`` and the
    next job runs (a stopped training ends the sweep when its jobs run in this process).
    """
    configure_run_output()
    out_dir = Path(cfg.paths.output_dir)
    try:
        try:
            metrics = run(cfg)
        except KeyboardInterrupt:  # Ctrl-C outside the fit (rendering, scoring)
            raise TrainingInterrupted(signal.SIGINT, None, None, None) from None
        except SystemExit as exit_:
            if exit_.code not in (None, 0):
                raise  # an exit with its own code (submitit's requeue): as it asked
            raise RunEndedEarlyError(f"the run ended before it finished (SystemExit({exit_.code!r}) from inside it); "
                                     "no metrics.json was written") from None
    except TrainingInterrupted as err:
        if in_sweep and _record_job_failure(cfg, out_dir, err, str(err)) and not _jobs_in_this_process():
            print(f"error in {out_dir}: {err} (recorded in error.json; the sweep goes on)", file=sys.stderr)
            return None
        print(f"error: {err}", file=sys.stderr)
        sys.exit(err.exit_code)
    except Exception as err:  # noqa: BLE001 - sorted below into user errors, sweep records and real bugs
        cause = user_error(err)
        message = user_message(cause) if cause is not None else str(err)
        if in_sweep:
            if _record_job_failure(cfg, out_dir, cause or err, message):
                print(f"error in {out_dir}: {message} (recorded in error.json; the sweep goes on)", file=sys.stderr)
            else:
                print(f"error: {message} (the sweep goes on)", file=sys.stderr)
            return None
        if cause is None and not isinstance(err, RunEndedEarlyError):
            raise
        print(f"error: {message}", file=sys.stderr)
        sys.exit(1 if isinstance(err, RunEndedEarlyError) else 2)
    (out_dir / "error.json").unlink(missing_ok=True)
    print_metrics(metrics, cfg.paths.output_dir)
    return _objective(cfg, metrics)


def _objective(cfg: DictConfig, metrics: dict) -> float | None:
    value = metrics.get(cfg.get("optimized_metric") or "test/mask_mse")
    return float(value) if isinstance(value, (int, float)) else None


# ``user_error`` and ``USER_ERRORS`` live in :mod:`selfmodel.base.errors` (a leaf every layer may import).
__all__ = ["USER_ERRORS", "job_dirname", "print_metrics", "run_entry", "user_error"]

"""A sweep's exit code says how many of its jobs failed (Hydra's own is 0 whenever the sweep itself ran).

A failing job of a sweep records its error and the sweep goes on (``selfmodel.run.cli``); it also leaves a marker file
``<sweep dir>/.failed-<job>.txt`` (:func:`record_failure`). :class:`SweepStatus`, a Hydra callback
(``hydra.callbacks`` in conf/config.yaml), removes the markers when a sweep starts and, when it ends, prints one
line and exits with the
number of failed jobs (capped at 100; 0 when all ran or were already finished). Markers are files, so jobs run
by a launcher in other processes (joblib) count too.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

from hydra.core.hydra_config import HydraConfig
from hydra.experimental.callback import Callback
from omegaconf import DictConfig

from selfmodel.base.atomic import atomic_write_text

MARKER_PREFIX = ".failed-"  # files, not folders: nothing under the sweep looks like a job folder
MAX_CODE = 100


def _sweep_dir(config: DictConfig | None = None) -> Path | None:
    try:
        hydra_cfg = config.hydra if config is not None and "hydra" in config else HydraConfig.get()
        return Path(str(hydra_cfg.sweep.dir))
    except (ValueError, AttributeError):
        return None


def record_failure(job_dir: Path, message: str) -> None:
    """Leave a marker for a failed job of the running sweep (nothing outside a sweep)."""
    sweep = _sweep_dir()
    if sweep is None:
        return
    name = Path(job_dir).name or "job"
    line = message.strip().splitlines()[0] if message.strip() else ""
    atomic_write_text(sweep / f"{MARKER_PREFIX}{name}.txt", line + "\n")


def failures(sweep_dir: Path) -> list[Path]:
    return sorted(Path(sweep_dir).glob(f"{MARKER_PREFIX}*.txt"))


class SweepStatus(Callback):
    """Exit a sweep with the number of its failed jobs."""

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        sweep = _sweep_dir(config)
        for marker in failures(sweep) if sweep is not None else []:
            marker.unlink(missing_ok=True)

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        sweep = _sweep_dir(config)
        if sweep is None:
            return
        failed = failures(sweep)
        if failed:
            names = ", ".join(p.stem[len(MARKER_PREFIX):] for p in failed[:5]) + (" ..." if len(failed) > 5 else "")
            print(f"sweep {sweep}: {len(failed)} job(s) failed ({names}); each job's error.json says why "
                  f"(exit code {min(len(failed), MAX_CODE)})", file=sys.stderr)
            sys.exit(min(len(failed), MAX_CODE))

"""A sweep's exit code says how many of its jobs failed (Hydra's own is 0 whenever the sweep itself ran).

A failing job of a sweep records its error and the sweep goes on (``selfmodel.cli``); it also leaves a marker in
``<sweep dir>/.failed/`` (:func:`record_failure`). :class:`SweepStatus`, a Hydra callback (``hydra.callbacks`` in
conf/config.yaml), empties that folder when a sweep starts and, when it ends, prints one line and exits with the
number of failed jobs (capped at 100; 0 when all ran or were already finished). Markers are files, so jobs run
by a launcher in other processes (joblib) count too.
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path
from typing import Any

from hydra.core.hydra_config import HydraConfig
from hydra.experimental.callback import Callback
from omegaconf import DictConfig

from selfmodel.io import atomic_write_text

MARKERS = ".failed"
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
    atomic_write_text(sweep / MARKERS / f"{name}.txt", message.strip().splitlines()[0] + "\n" if message else "\n")


def failures(sweep_dir: Path) -> list[Path]:
    return sorted((Path(sweep_dir) / MARKERS).glob("*.txt"))


class SweepStatus(Callback):
    """Exit a sweep with the number of its failed jobs."""

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        sweep = _sweep_dir(config)
        if sweep is not None:
            shutil.rmtree(sweep / MARKERS, ignore_errors=True)

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        sweep = _sweep_dir(config)
        if sweep is None:
            return
        failed = failures(sweep)
        if failed:
            names = ", ".join(p.stem for p in failed[:5]) + (" ..." if len(failed) > 5 else "")
            print(f"sweep {sweep}: {len(failed)} job(s) failed ({names}); each job's error.json says why "
                  f"(exit code {min(len(failed), MAX_CODE)})", file=sys.stderr)
            sys.exit(min(len(failed), MAX_CODE))

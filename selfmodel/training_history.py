"""A resumed run's history: its whole CSV log and its total fit time, across kills and re-runs.

Lightning's CSV logger deletes ``metrics.csv`` when a run starts again in its folder, so a resumed run kept only
the rows after the resume, and ``time/fit_s`` measured only the last part. Here:

- :func:`keep_csv_history` (called before a resumed fit) writes back the rows logged before the checkpoint's
  step, so the file holds the whole run once; rows after the checkpoint are dropped, because the resumed run
  logs those steps again;
- :class:`FitClock` keeps the fit seconds in every checkpoint, so ``time/fit_s`` is the total over every part
  of the run that the final weights went through (the part after the last checkpoint of a killed run is redone,
  and counted once).

Resuming in the middle of an epoch: the data loaders restart that epoch from its first batch (each sample's
background and noise are drawn from its own (seed, index, epoch) stream, so the result is the same whatever
process runs it), and Lightning's warning that the loader is not resumable mid-epoch is replaced by one line
saying so (:data:`MID_EPOCH_NOTE`).
"""

from __future__ import annotations

import csv
import io
import time
import warnings
from pathlib import Path

import lightning as L

from selfmodel.io import atomic_write_text

MID_EPOCH_WARNING = r".*resuming from a checkpoint that ended before the epoch ended.*"
MID_EPOCH_NOTE = ("note: resumed in the middle of an epoch; that epoch's remaining steps draw from its start again "
                  "(docs: selfmodel/training_history.py)")


class FitClock(L.Callback):
    """Seconds spent fitting, summed over resumes (stored in checkpoints under this callback's state)."""

    def __init__(self) -> None:
        self.before = 0.0
        self._started: float | None = None
        self._stopped: float | None = None

    def on_train_start(self, trainer, pl_module) -> None:
        self._started, self._stopped = time.time(), None

    def on_train_end(self, trainer, pl_module) -> None:
        self._stopped = time.time()

    def total(self) -> float:
        """Seconds of every earlier part (from the checkpoint) plus this fit's, up to its end."""
        if self._started is None:
            return self.before
        return self.before + ((self._stopped or time.time()) - self._started)

    def state_dict(self) -> dict:
        return {"fit_s": self.total()}

    def load_state_dict(self, state_dict: dict) -> None:
        self.before = float(state_dict.get("fit_s", 0.0))


def _csv_files(loggers: list) -> list[tuple[object, Path]]:
    out = []
    for logger in loggers:
        if isinstance(logger, L.pytorch.loggers.CSVLogger):
            out.append((logger, Path(logger.log_dir) / "metrics.csv"))
    return out


def _rows_before(path: Path, step: int) -> tuple[list[str], list[dict]]:
    with open(path, newline="", encoding="utf-8") as f:
        reader = csv.DictReader(f)
        header = list(reader.fieldnames or [])
        rows = []
        for row in reader:
            try:
                if int(float(row.get("step") or 0)) < step:
                    rows.append(row)
            except ValueError:
                continue
    return header, rows


def keep_csv_history(loggers: list, resume_step: int) -> int:
    """Before a fit that resumes at ``resume_step``: keep each CSV logger's rows of earlier steps (Lightning
    would delete the file). Returns how many rows were kept in all."""
    kept = 0
    for logger, path in _csv_files(loggers):
        if not path.is_file():
            continue
        header, rows = _rows_before(path, resume_step)
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=".*exists and is not empty.*")
            writer = logger.experiment  # created now: it deletes the old file
        buf = io.StringIO()
        out = csv.DictWriter(buf, fieldnames=header)
        out.writeheader()
        out.writerows(rows)
        atomic_write_text(path, buf.getvalue())
        writer.metrics_keys = sorted(header)
        kept += len(rows)
    return kept

"""A resumed run's history: its whole CSV log and its total fit time, across kills and re-runs.

Lightning's CSV logger deletes ``metrics.csv`` when a run starts again in its folder, so a resumed run kept only
the rows after the resume, and ``time/fit_s`` measured only the last part. Here:

- :func:`keep_csv_history` (called before a resumed fit) writes back the rows logged before the checkpoint's
  step, so the file holds the whole run once; rows after the checkpoint are dropped, because the resumed run
  logs those steps again;
- :class:`RunHistory` flushes the loggers with every checkpoint and keeps the fit seconds in it, so
  ``time/fit_s`` is the total over every part of the run that the final weights went through (the part after
  the last checkpoint of a killed run is redone, and counted once).

Resuming in the middle of an epoch: the data loaders restart that epoch from its first batch (each sample's
background and noise are drawn from its own (seed, index, epoch) stream, so the result is the same whatever
process runs it), and Lightning's warning that the loader is not resumable mid-epoch is replaced by one line
saying so (:data:`MID_EPOCH_NOTE`).
"""

from __future__ import annotations

import csv
import io
import re
import time
import warnings
from contextlib import contextmanager
from pathlib import Path

import lightning as L

from selfmodel.base.atomic import atomic_write_text

MID_EPOCH_WARNING = r".*resuming from a checkpoint that ended before the epoch ended.*"
MID_EPOCH_NOTE = ("note: resumed in the middle of an epoch; that epoch's remaining steps draw from its start again "
                  "(docs: selfmodel/training/history.py)")
#: Lightning's warnings on resuming that this project answers itself: pattern -> the line shown (None: nothing)
RESUME_WARNINGS: dict[str, str | None] = {
    MID_EPOCH_WARNING: MID_EPOCH_NOTE,
    # a moved run folder is recognised by content (selfmodel.run.folder); its checkpoints are where it is now
    r"The dirpath has changed from .*": None,
}


@contextmanager
def resume_warnings_explained():
    """Run a fit with Lightning's resume warnings of :data:`RESUME_WARNINGS` replaced by their line (or
    dropped); every other warning is shown as it would have been."""
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("default")
            yield
    finally:
        _reissue(caught)


def _reissue(caught: list) -> None:
    for w in caught:
        text = str(w.message)
        match = next((line for pattern, line in RESUME_WARNINGS.items() if re.match(pattern, text, re.S)), False)
        if match is False:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
        elif match is not None:
            print(match)


class RunHistory(L.Callback):
    """Seconds spent fitting, summed over resumes (stored in checkpoints under this callback's state); and the
    loggers flushed with every checkpoint (and once more at the next step, when the checkpoint step's own row has
    been logged), so a kill loses no log row of a step the checkpoint holds (Lightning's CSV logger otherwise
    writes every 100 steps)."""

    def __init__(self) -> None:
        self.before = 0.0
        self._started: float | None = None
        self._stopped: float | None = None
        self._flush = False

    def on_train_start(self, trainer, pl_module) -> None:
        self._started, self._stopped = time.time(), None

    def on_train_end(self, trainer, pl_module) -> None:
        self._stopped = time.time()

    def total(self) -> float:
        """Seconds of every earlier part (from the checkpoint) plus this fit's, up to its end."""
        if self._started is None:
            return self.before
        return self.before + ((self._stopped or time.time()) - self._started)

    def on_save_checkpoint(self, trainer, pl_module, checkpoint: dict) -> None:
        # Lightning logs a step's row after the checkpoint callbacks of that step: flush at the next step's start
        self._flush = True
        for logger in trainer.loggers:
            logger.save()

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx: int) -> None:
        if self._flush:
            self._flush = False
            for logger in trainer.loggers:
                logger.save()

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

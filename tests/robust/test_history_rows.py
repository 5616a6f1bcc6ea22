"""``kill -9`` at any point of a training loses no row of the history for good: a step's checkpoint is written only
once every row of that step (its training row, its validation row) is flushed, so the checkpoint a run resumes from
never holds a step whose rows are missing, and the resumed run writes the rest."""

import csv
import subprocess
import sys
from pathlib import Path

import pytest

from tests.helpers import TINY
from tests.robust.signals import callback

ROOT = Path(__file__).resolve().parents[2]
ARGS = [*TINY, "trainer.max_steps=8", "trainer.val_check_interval=3", "logger=csv"]


def _rows(folder: Path) -> tuple[list[str], list[str]]:
    """(steps of the training rows, steps of the validation rows) of the run's CSV history."""
    with open(folder / "csv" / "metrics.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    return ([r["step"] for r in rows if r.get("train/loss")], [r["step"] for r in rows if r.get("val/mask_mse")])


def _train(tmp_path: Path, run: Path, *extra: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(ROOT / "train.py"), *ARGS, f"paths.cache_dir={tmp_path / 'cache'}",
                           f"hydra.run.dir={run}", *extra], capture_output=True, text=True, cwd=tmp_path, timeout=600)


@pytest.fixture(scope="module")
def whole(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("whole")
    res = _train(tmp, tmp / "run", "callbacks.model_checkpoint.every_n_train_steps=3")
    assert res.returncode == 0, res.stderr[-3000:]
    return _rows(tmp / "run")


KILLS = [
    # the case: the step's checkpoint, then kill -9 before its validation row is flushed
    ("validation_start", 3, 3),
    # other moments it does not list: in the middle of the validation, after it, right after a checkpoint of a
    # step without a validation, and while the checkpoint is being made
    ("validation_batch_end", 3, 3),
    ("validation_end", 6, 3),
    ("train_batch_end", 4, 2),
    ("save_checkpoint", 6, 3),
]


@pytest.mark.parametrize(("hook", "step", "every"), KILLS, ids=[f"{h}@{s}" for h, s, _ in KILLS])
def test_kill_9_loses_no_row_for_good(tmp_path, whole, hook, step, every):
    run = tmp_path / "run"
    kill = callback("kill", "SignalAt", signum="SIGKILL", step=step, hook=hook, once=tmp_path / "sent")
    steps = f"callbacks.model_checkpoint.every_n_train_steps={every}"
    first = _train(tmp_path, run, steps, kill)
    assert first.returncode == -9, first.stderr[-3000:]
    second = _train(tmp_path, run, steps, kill)
    assert second.returncode == 0, second.stderr[-3000:]
    assert _rows(run) == whole  # every training and validation row once, as in the run never killed

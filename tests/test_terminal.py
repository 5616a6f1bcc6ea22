"""What a user reads on the terminal: one line per event, a progress bar over the budget, and nothing from the
libraries (advertising, deprecation notices) above the results table."""

import subprocess
import sys
from pathlib import Path

import lightning as L

from selfmodel.training.progress import BudgetProgressBar, budget_text, time_left
from tests.helpers import TINY

ROOT = Path(__file__).resolve().parents[1]


def test_train_prints_each_event_once_and_the_budget_not_epochs(tmp_path):
    run = tmp_path / "run"
    overrides = [o for o in TINY if not o.startswith("trainer.enable_progress_bar")]
    res = subprocess.run(
        [sys.executable, str(ROOT / "train.py"), *overrides, "trainer.enable_progress_bar=true",
         f"paths.cache_dir={tmp_path / 'cache'}", f"hydra.run.dir={run}"],
        capture_output=True, text=True, cwd=ROOT, timeout=600,
    )
    assert res.returncode == 0, res.stderr[-2000:]
    out = res.stdout + res.stderr
    table = res.stdout.index("test/mask_mse")  # the results table is the last thing on stdout
    lines = [line.strip() for line in (res.stdout[:table] + "\n" + res.stderr).splitlines() if line.strip()]
    assert lines.count("Seed set to 0") == 1, lines
    assert not any(line.startswith("INFO:") for line in lines), lines
    assert "Tip:" not in out and "litlogger" not in out and "litmodels" not in out
    assert "LeafSpec" not in out and "weights_only" not in out and "OpenGL_accelerate" not in out
    assert "Epoch" not in out and "/-2" not in out
    bar = [line for line in lines if line.startswith("train ")]
    assert bar and "6/6 steps" in bar[-1] and "left" in bar[-1], lines  # TINY: trainer.max_steps=6
    # the same events, once each, in the run's log file
    log = (run / "train.log").read_text()
    assert log.count("Seed set to 0") == 1 and "Tip:" not in log


def test_the_budget_left_comes_from_the_timer():
    timed = L.Trainer(max_steps=10, max_time="00:00:02:05", logger=False, enable_checkpointing=False,
                      callbacks=[BudgetProgressBar()])
    assert time_left(timed) == 125.0  # not started: all of it
    assert budget_text(timed) == "· 2:05 left"
    untimed = L.Trainer(max_steps=10, logger=False, enable_checkpointing=False, callbacks=[BudgetProgressBar()])
    assert time_left(untimed) is None and budget_text(untimed) == ""
    assert isinstance(untimed.progress_bar_callback, BudgetProgressBar)

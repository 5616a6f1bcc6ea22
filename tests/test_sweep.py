"""Hydra multirun through the real entry point: failures stay in their job, re-runs fill in what is missing."""

import json
import subprocess
import sys
from pathlib import Path

from tests.helpers import TINY

ROOT = Path(__file__).resolve().parents[1]


def _sweep(sweep_dir: Path, cache: Path, *overrides: str) -> subprocess.CompletedProcess:
    cmd = [
        sys.executable,
        str(ROOT / "train.py"),
        "-m",
        *TINY,
        f"paths.cache_dir={cache}",
        f"hydra.sweep.dir={sweep_dir}",
        "logger=none",
        *overrides,
    ]
    return subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=600)


def _job(sweep: Path, override: str) -> Path:
    found = [
        d
        for d in sweep.iterdir()
        if d.is_dir() and override in (d / ".hydra" / "overrides.yaml").read_text().split()
    ]
    assert len(found) == 1, (override, list(sweep.iterdir()))
    return found[0]


def test_a_failing_job_leaves_the_others_and_a_rerun_fills_in_only_the_missing(tmp_path):
    sweep, cache = tmp_path / "sweep", tmp_path / "cache"
    res = _sweep(sweep, cache, "noise=sp", "noise.p=0.05,1.5")
    assert res.returncode == 1, res.stderr[-2000:]  # the exit code counts the failed jobs (issue 14)
    assert "1 job(s) failed" in res.stderr
    good, bad = _job(sweep, "noise.p=0.05"), _job(sweep, "noise.p=1.5")
    metrics = json.loads((good / "metrics.json").read_text())
    assert metrics["test/mask_mse"] >= 0
    error = json.loads((bad / "error.json").read_text())
    assert "noise.p must be in [0, 1], got 1.5" in error["error"]
    assert not (bad / "metrics.json").exists()

    stamp = (good / "metrics.json").stat().st_mtime_ns
    res = _sweep(sweep, cache, "noise=sp", "noise.p=0.05,0.1")
    assert res.returncode == 0, res.stderr[-2000:]
    assert "already finished, skipped" in res.stdout
    assert (good / "metrics.json").stat().st_mtime_ns == stamp  # not run again
    assert (_job(sweep, "noise.p=0.1") / "metrics.json").is_file()

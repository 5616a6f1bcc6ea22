"""Hydra multirun through the real entry point: failures stay in their job, re-runs fill in what is missing, also
after the launcher was killed; the sweep through submitit's launcher (the SLURM launcher's code path on this
machine) and a DDP run on CPU over two processes finish with metrics."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from selfmodel.report.gather import gather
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


def _metrics_files(sweep: Path) -> dict[str, int]:
    """job folder name -> metrics.json's mtime (ns), for every job that finished."""
    return {p.parent.name: p.stat().st_mtime_ns for p in sweep.glob("*/metrics.json")}


@pytest.mark.slow
def test_a_sweep_through_submitit_local_finishes_every_job_with_metrics(tmp_path):
    # submitit_local: submitit's executor on this machine, the code path of hydra/launcher=submitit_slurm
    sweep, cache = tmp_path / "sweep", tmp_path / "cache"
    res = _sweep(sweep, cache, "hydra/launcher=submitit_local", "noise=none,sp")
    assert res.returncode == 0, res.stderr[-3000:]
    assert "Submitit 'local' sweep output dir" in res.stdout + res.stderr
    assert (sweep / ".submitit").is_dir()  # each job ran as a submitit job (its logs and pickles)
    df = gather(sweep)
    assert sorted(df["noise"]) == ["none", "sp"] and (df["status"] == "ok").all()
    assert all(df["test/mask_mse"] >= 0) and all((sweep / j / "test_per_pose.csv").is_file() for j in df["job"])


@pytest.mark.slow
def test_ddp_on_cpu_with_two_processes_finishes_with_metrics(tmp_path):
    out = tmp_path / "run"
    cmd = [sys.executable, str(ROOT / "train.py"), "trainer=ddp", "trainer.accelerator=cpu", "trainer.devices=2",
           *TINY, f"paths.cache_dir={tmp_path / 'cache'}", f"hydra.run.dir={out}", "logger=none"]
    res = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    said = res.stdout + res.stderr
    assert "distributed_backend=gloo" in said and "MEMBER: 2/2" in said  # two processes over gloo
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["train/steps"] == 6 and metrics["test/mask_mse"] >= 0
    assert (out / "checkpoints" / "last.ckpt").is_file() and (out / "test_per_pose.csv").is_file()


@pytest.mark.slow
def test_a_sweep_resumed_after_its_launcher_was_killed_fills_in_only_what_is_missing(tmp_path):
    sweep, cache = tmp_path / "sweep", tmp_path / "cache"
    levels = "noise.p=0.05,0.1,0.2,0.3"
    cmd = [sys.executable, str(ROOT / "train.py"), "-m", *TINY, f"paths.cache_dir={cache}",
           f"hydra.sweep.dir={sweep}", "logger=none", "noise=sp", levels, "hydra/launcher=joblib",
           "hydra.launcher.n_jobs=2"]
    launcher = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                start_new_session=True)
    try:
        deadline = time.time() + 300
        while not _metrics_files(sweep) and time.time() < deadline and launcher.poll() is None:
            time.sleep(0.2)
    finally:
        os.killpg(launcher.pid, signal.SIGKILL)  # the launcher and its workers, mid-sweep
        launcher.wait()
    done = _metrics_files(sweep)
    assert 1 <= len(done) < 4, done  # killed with some jobs finished and some not

    res = _sweep(sweep, cache, "noise=sp", levels, "hydra/launcher=joblib", "hydra.launcher.n_jobs=2")
    assert res.returncode == 0, res.stderr[-3000:]
    after = _metrics_files(sweep)
    assert len(after) == 4
    assert {job: after[job] for job in done} == done  # the finished jobs were not run again
    assert res.stdout.count("already finished, skipped") == len(done)
    assert (gather(sweep)["status"] == "ok").all()

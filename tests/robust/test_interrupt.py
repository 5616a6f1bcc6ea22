"""A run that did not finish never exits 0. A stop signal during training (SIGTERM of a preemption or a time limit,
and the others a cluster or a user sends) writes a checkpoint at the next whole step and ends the run with
128 + the signal's number and one line; the same command resumes from that checkpoint. A sweep with such a job
exits non-zero, and a job of ``hydra/launcher=submitit_local`` that is preempted resumes on its requeue."""

import csv
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from selfmodel.run.train import train
from selfmodel.training.interrupt import TrainingInterrupted
from tests.helpers import TINY, compose_config
from tests.robust.signals import callback

ROOT = Path(__file__).resolve().parents[2]
STEPS = 8  # trainer.max_steps below
SMALL = [*TINY, f"trainer.max_steps={STEPS}", "trainer.val_check_interval=4",
         "callbacks.model_checkpoint.every_n_train_steps=100"]  # no periodic checkpoint before the signal


def _train_rows(folder: Path) -> list[str]:
    with open(folder / "csv" / "metrics.csv", newline="") as f:
        return [row["step"] for row in csv.DictReader(f) if row.get("train/loss")]


def _ckpt_step(folder: Path) -> int:
    return int(torch.load(folder / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False)["global_step"])


@pytest.fixture(scope="module")
def whole(tmp_path_factory):
    """The same run, never interrupted."""
    out = tmp_path_factory.mktemp("whole")
    metrics = train(compose_config(out, tmp_path_factory.mktemp("cache"), SMALL))
    return out, metrics


@pytest.mark.parametrize("name", ["SIGTERM", "SIGINT", "SIGHUP", "SIGUSR1", "SIGUSR2", "SIGXCPU"])
def test_a_stop_signal_checkpoints_the_step_and_the_run_resumes_from_it(tmp_path, whole, name):
    signum = signal.Signals[name]
    # the signal's default action whatever the runner was started with (nohup ignores SIGHUP, a background job of
    # a non-interactive shell SIGINT); that an ignored signal stays ignored is the next test
    previous = signal.signal(signum, signal.SIG_DFL)
    try:
        _stop_and_resume(tmp_path, whole, name, signum)
    finally:
        signal.signal(signum, previous)


def _stop_and_resume(tmp_path, whole, name: str, signum: signal.Signals) -> None:
    cfg = compose_config(tmp_path / "run", tmp_path / "cache", [*SMALL, callback("stop", "SignalAt", signum=name,
                                                                                 step=3, once=tmp_path / "sent")])
    with pytest.raises(TrainingInterrupted) as info:
        train(cfg)
    err = info.value
    assert err.signum == signum and err.step == 3 and err.exit_code == 128 + int(signum)
    assert str(err) == (f"training stopped by {name} at step 3 of {STEPS}, before it finished: the checkpoint of "
                        f"step 3 is {tmp_path / 'run' / 'checkpoints' / 'last.ckpt'}; no metrics.json was "
                        "written; run the same command again to resume")
    assert _ckpt_step(tmp_path / "run") == 3 and not (tmp_path / "run" / "metrics.json").exists()
    assert signal.getsignal(signum) in (signal.SIG_DFL, signal.default_int_handler)  # handlers given back
    resumed = train(cfg)
    assert resumed["train/steps"] == STEPS
    assert _train_rows(tmp_path / "run") == _train_rows(whole[0])  # every step once
    assert resumed["test/mask_mse"] == pytest.approx(whole[1]["test/mask_mse"], rel=0.5)


def test_an_ignored_signal_stays_ignored(tmp_path):
    previous = signal.signal(signal.SIGHUP, signal.SIG_IGN)  # nohup
    try:
        cfg = compose_config(tmp_path / "run", tmp_path / "cache",
                             [*SMALL, callback("stop", "SignalAt", signum="SIGHUP", step=2)])
        assert train(cfg)["train/steps"] == STEPS
    finally:
        signal.signal(signal.SIGHUP, previous)


def _cli(cwd: Path, *args: str, script: str = "train.py", timeout: int = 600) -> subprocess.CompletedProcess:
    # the test callbacks (tests.robust.signals) importable in a launcher's workers too, which do not start from
    # the script's folder
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))}
    return subprocess.run([sys.executable, str(ROOT / script), *args], capture_output=True, text=True, cwd=cwd,
                          timeout=timeout, env=env)


def test_a_sigtermed_run_exits_143_with_one_line_and_the_same_command_resumes(tmp_path, whole):
    run = tmp_path / "run"
    args = [*SMALL, f"paths.cache_dir={tmp_path / 'cache'}", f"hydra.run.dir={run}",
            callback("stop", "SignalAt", signum="SIGTERM", step=5, once=tmp_path / "sent")]
    first = _cli(tmp_path, *args)
    assert first.returncode == 143, first.stderr[-3000:]
    assert first.stderr.strip().splitlines()[-1] == (
        f"error: training stopped by SIGTERM at step 5 of {STEPS}, before it finished: the checkpoint of step 5 is "
        f"{run / 'checkpoints' / 'last.ckpt'}; no metrics.json was written; run the same command again to resume")
    assert "Received SIGTERM" not in first.stdout + first.stderr and "Traceback" not in first.stderr
    assert not (run / "metrics.json").exists() and _ckpt_step(run) == 5
    second = _cli(tmp_path, *args)
    assert second.returncode == 0, second.stderr[-3000:]
    assert (run / "metrics.json").is_file() and _train_rows(run) == _train_rows(whole[0])


@pytest.mark.parametrize("launcher", [[], ["hydra/launcher=joblib", "hydra.launcher.n_jobs=1"]],
                         ids=["basic", "joblib_one_job"])
def test_a_sweep_with_a_sigtermed_job_exits_non_zero_and_its_rerun_finishes(tmp_path, launcher):
    """Jobs that run in the launcher's own process: the signal was for the sweep, so no further job starts."""
    sweep = tmp_path / "sweep"
    args = ["-m", *SMALL, "logger=csv", f"paths.cache_dir={tmp_path / 'cache'}", f"hydra.sweep.dir={sweep}",
            *launcher, "noise=sp", "noise.p=0.05,0.1",
            callback("stop", "SignalAt", signum="SIGTERM", step=2, once=tmp_path / "sent")]
    first = _cli(tmp_path, *args)
    assert first.returncode == 143, first.stderr[-3000:]
    assert "stopped by SIGTERM" in first.stderr.strip().splitlines()[-1]
    assert "the sweep goes on" not in first.stderr and not list(sweep.glob("*/metrics.json"))
    second = _cli(tmp_path, *args)
    assert second.returncode == 0, second.stderr[-3000:]
    jobs = sorted(p.parent for p in sweep.glob("*/metrics.json"))
    assert len(jobs) == 2 and all(_ckpt_step(job) == STEPS for job in jobs)


def test_a_sweep_job_stopped_in_a_worker_fails_the_sweep(tmp_path):
    """A launcher with worker processes: only that job stops; the others finish; the sweep counts the failure."""
    sweep = tmp_path / "sweep"
    args = ["-m", *SMALL, "logger=none", f"paths.cache_dir={tmp_path / 'cache'}", f"hydra.sweep.dir={sweep}",
            "hydra/launcher=joblib", "hydra.launcher.n_jobs=2", "noise=sp", "noise.p=0.05,0.1",
            callback("stop", "SignalAt", signum="SIGTERM", step=2, once=tmp_path / "sent")]
    res = _cli(tmp_path, *args, timeout=900)
    assert res.returncode == 1, res.stderr[-3000:]
    assert "1 job(s) failed" in res.stderr
    assert len(list(sweep.glob("*/metrics.json"))) == 1
    failed = [p for p in sweep.glob("*/error.json")]
    assert len(failed) == 1 and "stopped by SIGTERM" in failed[0].read_text()


def test_a_preempted_submitit_job_resumes_from_its_checkpoint_on_requeue(tmp_path, whole):
    pytest.importorskip("hydra_plugins.hydra_submitit_launcher")
    sweep = tmp_path / "sweep"
    args = ["-m", *SMALL, f"paths.cache_dir={tmp_path / 'cache'}", f"hydra.sweep.dir={sweep}",
            "hydra/launcher=submitit_local", "hydra.launcher.timeout_min=10", "noise=none",
            callback("stop", "SignalAt", signum="SIGUSR2", step=5, once=tmp_path / "sent")]
    res = _cli(tmp_path, *args, timeout=900)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-3000:]
    assert (tmp_path / "sent").is_file()  # it was preempted
    job = next(sweep.glob("*/metrics.json")).parent
    logs = "".join(p.read_text() for p in (sweep / ".submitit").rglob("*.err")) + "".join(
        p.read_text() for p in (sweep / ".submitit").rglob("*.out"))
    assert "Requeued job" in logs and "resumed from step 5" in logs, logs[-3000:]
    assert _train_rows(job) == _train_rows(whole[0]) and _ckpt_step(job) == STEPS

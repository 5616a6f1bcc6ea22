"""One writer per run folder, and idempotent re-runs. A run holds its folder's lock (``.run.lock``: the holder's
pid, host, start and command) while it works; a second run into the folder is refused in one line naming the
holder; a lock left by a run that was killed is taken over. A finished run run again does nothing, says so, exits 0
and rewrites nothing."""

import csv
import hashlib
import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from selfmodel.run.evaluate import evaluate
from selfmodel.run.folder_lock import LOCK_FILE, FolderLockedError, folder_lock
from selfmodel.run.train import train
from tests.helpers import TINY, compose_config
from tests.robust.signals import callback

ROOT = Path(__file__).resolve().parents[2]


def _tree(folder: Path) -> dict[str, str]:
    """Every file's hash (Hydra's append-only train.log aside)."""
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file() and p.name != "train.log"}


def _cli(cwd: Path, run: Path, *extra: str, script: str = "train.py", wait: bool = True):
    cmd = [sys.executable, str(ROOT / script), *TINY, f"paths.cache_dir={cwd / 'cache'}", f"hydra.run.dir={run}",
           *extra]
    if not wait:
        return subprocess.Popen(cmd, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=600)


def test_a_second_training_into_a_busy_folder_is_refused_and_the_first_is_untouched(tmp_path):
    run, go_on = tmp_path / "run", tmp_path / "go_on"
    hold = callback("hold", "WaitFor", path=go_on, step=2)  # the first run waits at step 2 until told to go on
    first = _cli(tmp_path, run, hold, wait=False)
    try:
        deadline = time.time() + 300
        while not (run / LOCK_FILE).is_file() and first.poll() is None and time.time() < deadline:
            time.sleep(0.1)
        assert (run / LOCK_FILE).is_file(), first.communicate()[1][-3000:]
        second = _cli(tmp_path, run, hold)
        go_on.write_text("")
        assert second.returncode == 2, second.stderr[-3000:]
        line = second.stderr.strip().splitlines()[-1]
        assert line.startswith(f"error: {run} is being written by another run (pid {first.pid} on "
                               f"{socket.gethostname()}, since ")
        assert "nothing was written: wait for it to finish, or run in another folder (hydra.run.dir=...)" in line
        out, err = first.communicate(timeout=600)
    finally:
        if first.poll() is None:
            first.kill()
    assert first.returncode == 0, err[-3000:]
    assert sorted(p.name for p in (run / "checkpoints").iterdir()) == ["last.ckpt"]  # no last-v1.ckpt
    with open(run / "csv" / "metrics.csv", newline="") as f:
        rows = [r["step"] for r in csv.DictReader(f) if r.get("train/loss")]
    assert len(rows) == len(set(rows))  # no duplicated cells
    assert not (run / LOCK_FILE).exists()


def test_a_lock_left_by_a_killed_run_is_taken_over(tmp_path, capsys):
    out, cache = tmp_path / "run", tmp_path / "cache"
    holder = subprocess.Popen([sys.executable, "-c", "import time\nfrom selfmodel.run.folder_lock import folder_lock\n"
                               f"with folder_lock({str(out)!r}, 'train'):\n    print('held', flush=True)\n"
                               "    time.sleep(600)\n"], cwd=ROOT, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(FolderLockedError, match=rf"is being written by another run \(pid {holder.pid} on "):
            train(compose_config(out, cache, TINY))
        assert sorted(p.name for p in out.iterdir()) == [LOCK_FILE]  # nothing written
    finally:
        holder.kill()
        holder.wait()
    record = json.loads((out / LOCK_FILE).read_text())
    assert record["pid"] == holder.pid and record["host"] == socket.gethostname()
    capsys.readouterr()
    train(compose_config(out, cache, TINY))
    said = capsys.readouterr().out
    assert f"{out / LOCK_FILE} was left by pid {holder.pid} on {socket.gethostname()}" in said
    assert "taken over" in said and (out / "metrics.json").is_file() and not (out / LOCK_FILE).exists()


def test_a_lock_of_another_host_is_refused_while_its_holder_may_live(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / LOCK_FILE).write_text(json.dumps({"pid": 1, "host": "node-17", "started": "2026-01-01T00:00:00",
                                             "command": "train.py"}))
    with pytest.raises(FolderLockedError, match=r"pid 1 on node-17"), folder_lock(out, "train"):
        pass
    old = time.time() - 3 * 3600  # a holder on another host that has not touched its lock for hours
    os.utime(out / LOCK_FILE, (old, old))
    with folder_lock(out, "train"):
        assert json.loads((out / LOCK_FILE).read_text())["pid"] == os.getpid()


def test_the_lock_is_released_when_the_run_fails(tmp_path):
    file_data = [o for o in TINY if not o.startswith("data.n_")]
    cfg = compose_config(tmp_path / "run", tmp_path / "cache", [*file_data, "data=npz", f"data.path={tmp_path}/no.npz"])
    with pytest.raises(Exception, match="no such file"):
        train(cfg)
    assert not (tmp_path / "run" / LOCK_FILE).exists()


def test_a_finished_training_run_again_does_nothing_and_says_so(tmp_path, capsys):
    out, cache = tmp_path / "run", tmp_path / "cache"
    first = train(compose_config(out, cache, TINY))
    before = _tree(out)
    capsys.readouterr()
    again = train(compose_config(out, cache, TINY))
    assert f"{out}: already finished, skipped (metrics.json of this config); nothing was run or written" in \
        capsys.readouterr().out
    assert again == first and _tree(out) == before


def test_a_finished_scoring_run_again_does_nothing(tmp_path):
    out, cache = tmp_path / "run", tmp_path / "cache"
    args = ["model=denoise", "data.resolution=32", "data.n_train=8", "data.n_val=2", "data.n_test=4",
            "data.progress=false", "noise=sp", "noise.p=0.1", "denoise=median"]
    first = evaluate(compose_config(out, cache, args))
    before = _tree(out)
    assert evaluate(compose_config(out, cache, args)) == first and _tree(out) == before


def test_the_command_line_rerun_exits_0_and_appends_no_row(tmp_path):
    run = tmp_path / "run"
    assert _cli(tmp_path, run).returncode == 0
    before = _tree(run)
    res = _cli(tmp_path, run)
    assert res.returncode == 0, res.stderr[-3000:]
    assert "already finished, skipped" in res.stdout and _tree(run) == before

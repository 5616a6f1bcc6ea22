"""Every file and folder error goes through one path that names the file or folder: a run folder that cannot be
written (mode 555, a read-only file system, a path that is a file), a sweep folder likewise, a render cache that
cannot be written, a full disk while a file is written. One line, exit code 2, before Hydra or a traceback."""

import errno
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from selfmodel.base import atomic
from selfmodel.base.errors import user_message
from selfmodel.run import cli
from selfmodel.run.config_check import ConfigError, check_config
from selfmodel.run.train import train
from tests.helpers import TINY, compose_config, mounted_tmpfs

ROOT = Path(__file__).resolve().parents[2]
NO_DAC = ["--bounding-set=-dac_override,-dac_read_search", "--inh-caps=-dac_override,-dac_read_search"]


def _as_a_user(cmd: list[str], probe: Path) -> list[str]:
    """``cmd`` run so that file modes apply (root without its override capabilities); skip where impossible."""
    if os.geteuid() != 0:
        return cmd
    setpriv = shutil.which("setpriv")
    if setpriv is None or subprocess.run([setpriv, *NO_DAC, "touch", str(probe / "x")],
                                         capture_output=True).returncode == 0:
        pytest.skip("needs file modes to apply (setpriv without CAP_DAC_OVERRIDE)")
    return [setpriv, *NO_DAC, *cmd]


def _train_cli(cwd: Path, *args: str, prefix=(), timeout: int = 300) -> subprocess.CompletedProcess:
    return subprocess.run([*prefix, sys.executable, str(ROOT / "train.py"), *TINY, *args], capture_output=True,
                          text=True, cwd=cwd, timeout=timeout)


def _last(res: subprocess.CompletedProcess) -> str:
    assert res.returncode == 2 and "Traceback" not in res.stderr, res.stdout[-1500:] + res.stderr[-3000:]
    return res.stderr.strip().splitlines()[-1]


def test_a_mode_555_run_folder_is_one_line_naming_it(tmp_path):
    run = tmp_path / "run"
    run.mkdir(mode=0o555)
    res = _train_cli(tmp_path, f"paths.cache_dir={tmp_path / 'cache'}", f"hydra.run.dir={run}",
                     prefix=_as_a_user([], run))
    assert _last(res) == (f"error: hydra.run.dir: {run} cannot be written (permission denied); make it writable "
                          "or choose another folder (hydra.run.dir=DIR)")


def test_a_mode_555_sweep_folder_and_parent_are_one_line(tmp_path):
    parent = tmp_path / "ro"
    parent.mkdir(mode=0o555)
    res = _train_cli(tmp_path, "-m", "noise=none", f"paths.cache_dir={tmp_path / 'cache'}",
                     f"hydra.sweep.dir={parent / 'sweep'}", prefix=_as_a_user([], parent))
    assert _last(res) == (f"error: hydra.sweep.dir: {parent / 'sweep'}: {parent} cannot be written (permission "
                          "denied); make it writable or choose another folder (hydra.sweep.dir=DIR)")


def test_a_render_cache_that_cannot_be_written_is_refused_before_any_work(tmp_path):
    cache = tmp_path / "cache"
    cache.mkdir(mode=0o555)
    res = _train_cli(tmp_path, f"paths.cache_dir={cache}", f"hydra.run.dir={tmp_path / 'run'}",
                     prefix=_as_a_user([], cache))
    assert _last(res) == (f"error: paths.cache_dir: {cache} cannot be written (permission denied); make it "
                          "writable or choose another folder (paths.cache_dir=DIR)")


def test_a_run_folder_on_a_read_only_file_system_is_one_line(tmp_path):
    with mounted_tmpfs(tmp_path / "ro", "ro,size=1m", "a read-only file system") as ro:
        res = _train_cli(tmp_path, f"paths.cache_dir={tmp_path / 'cache'}", f"hydra.run.dir={ro / 'run'}")
        assert _last(res) == (f"error: hydra.run.dir: {ro / 'run'}: {ro} is on a read-only file system; choose a "
                              "folder on a writable disk (hydra.run.dir=DIR)")


def test_a_run_folder_that_is_a_file_is_one_line(tmp_path):
    run = tmp_path / "run"
    run.write_text("not a folder")
    res = _train_cli(tmp_path, f"paths.cache_dir={tmp_path / 'cache'}", f"hydra.run.dir={run}")
    assert _last(res) == f"error: hydra.run.dir: {run} is a file, not a folder; choose a folder (hydra.run.dir=DIR)"


def test_a_checkpoint_folder_that_is_a_file_is_refused_before_any_work(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "checkpoints").write_text("x")
    with pytest.raises(ConfigError, match=rf"^callbacks.model_checkpoint.dirpath: {out / 'checkpoints'} is a file, "
                                          r"not a folder"):
        check_config(compose_config(out, tmp_path / "cache", TINY), "train")


def _fsync_fails_for(name_part: str, code: int, monkeypatch) -> None:
    real = atomic.os.fsync

    def fsync(fd):
        if name_part in os.readlink(f"/proc/self/fd/{fd}"):
            raise OSError(code, os.strerror(code))
        return real(fd)

    monkeypatch.setattr(atomic.os, "fsync", fsync)


def test_a_full_disk_while_the_render_cache_is_written_is_one_line_naming_the_file(tmp_path, monkeypatch, capsys):
    _fsync_fails_for(".renders-", errno.ENOSPC, monkeypatch)
    cfg = compose_config(tmp_path / "run", tmp_path / "cache", TINY)
    with pytest.raises(SystemExit) as info:
        cli.run_entry(train, cfg)
    assert info.value.code == 2
    line = capsys.readouterr().err.strip().splitlines()[-1]
    assert line.startswith(f"error: cannot write {tmp_path / 'cache' / 'renders'}/renders-")
    assert ".npz: no space left on the device (" in line and "free); free space there or write elsewhere" in line
    assert not list((tmp_path / "cache" / "renders").glob(".renders-*"))  # no partial file left


@pytest.mark.parametrize(("code", "words"), [(errno.EDQUOT, "disk quota exceeded"), (errno.EIO, "input/output error"),
                                             (errno.EROFS, "read-only file system")])
def test_other_write_failures_name_the_file_too(tmp_path, monkeypatch, code, words):
    _fsync_fails_for("metrics.json", code, monkeypatch)
    with pytest.raises(OSError) as info:
        atomic.atomic_write_text(tmp_path / "metrics.json", "{}")
    assert info.value.filename == str(tmp_path / "metrics.json")
    assert user_message(info.value).startswith(f"cannot write {tmp_path / 'metrics.json'}: {words}")


def test_a_results_file_that_is_a_folder_is_one_line(tmp_path, capsys):
    out = tmp_path / "run"
    (out / "metrics.json").mkdir(parents=True)
    cfg = compose_config(out, tmp_path / "cache", ["model=denoise", "data.resolution=32", "data.n_train=4",
                                                   "data.n_val=2", "data.n_test=2", "data.progress=false"])
    from selfmodel.run.evaluate import evaluate

    with pytest.raises(SystemExit):
        cli.run_entry(evaluate, cfg)
    assert capsys.readouterr().err.strip().splitlines()[-1] == (
        f"error: cannot write {out / 'metrics.json'}: it is a folder, not a file; remove or rename it")

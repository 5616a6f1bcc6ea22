"""The render cache's location is resolved once (an empty SELFMODEL_CACHE is unset, ``~`` and ``$VAR`` are
expanded, a relative one is taken from the launch folder) and checked before any work (a folder that can be
written); a render that cannot fit the disk or the memory is refused up front, naming the keys to change."""

import os
import shutil
import subprocess
import sys
from collections import namedtuple
from pathlib import Path

import numpy as np
import pytest

from selfmodel.base.locations import cache_root, expand_location
from selfmodel.data import cache as cache_module
from selfmodel.data.cache import estimated_render_bytes
from selfmodel.data.sim import SimDataModule
from selfmodel.run.config_check import ConfigError, check_config
from tests.helpers import TINY, compose_config, mounted_tmpfs

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("value", ["", "   "])
def test_an_empty_selfmodel_cache_is_unset(tmp_path, monkeypatch, value):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("SELFMODEL_CACHE", value)
    cfg = compose_config(tmp_path / "run", None)
    assert cfg.paths.cache_dir == str(tmp_path / ".cache")  # not "", which put the renders at /renders
    assert cfg.data.cache_dir == str(tmp_path / ".cache" / "renders")


def test_home_variables_and_relative_locations_are_expanded(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    for value, expected in (("~/x", tmp_path / "home" / "x"), ("$HOME/y", tmp_path / "home" / "y"),
                            ("rel/z", tmp_path / "rel" / "z"), ("a/../b", tmp_path / "b")):
        monkeypatch.setenv("SELFMODEL_CACHE", value)
        assert compose_config(tmp_path / "run", None).paths.cache_dir == str(expected)
    assert expand_location("~/q") == tmp_path / "home" / "q"
    assert cache_root("/default") == str(tmp_path / "b")
    monkeypatch.delenv("SELFMODEL_CACHE")
    assert cache_root("/default") == "/default"


def test_a_data_cache_dir_with_a_tilde_is_expanded(tmp_path, monkeypatch):
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    dm = SimDataModule(resolution=16, n_train=2, n_val=1, n_test=1, cache_dir="~/renders", progress=False)
    assert dm.cache_dir == str(tmp_path / "home" / "renders")


def test_a_cache_location_that_is_a_file_is_refused_before_any_work(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "afile").write_text("x")
    monkeypatch.setenv("SELFMODEL_CACHE", str(tmp_path / "afile"))
    cfg = compose_config(tmp_path / "run", None, TINY)
    with pytest.raises(ConfigError, match=r"^paths.cache_dir: .*afile \(from SELFMODEL_CACHE\) is a file, not a "
                                          r"folder") as info:
        check_config(cfg, "train")
    assert "\n" not in str(info.value)
    monkeypatch.delenv("SELFMODEL_CACHE")
    cfg = compose_config(tmp_path / "run", None, [*TINY, f"data.cache_dir={tmp_path / 'afile' / 'renders'}"])
    with pytest.raises(ConfigError, match=r"^data.cache_dir: .*afile is a file, not a folder"):
        check_config(cfg, "train")
    assert not (tmp_path / "run").exists()


def test_the_cli_puts_a_tilde_cache_in_home_and_makes_no_folder_named_tilde(tmp_path):
    home, work = tmp_path / "home", tmp_path / "work"
    work.mkdir()
    env = {**os.environ, "HOME": str(home), "SELFMODEL_CACHE": "~/x"}
    res = subprocess.run([sys.executable, str(ROOT / "train.py"), *TINY, "trainer.max_steps=1", "logger=none",
                          "callbacks=none", "model.evaluation.n_3d_poses=0", "model.evaluation.n_picture_poses=0",
                          f"hydra.run.dir={tmp_path / 'run'}"], capture_output=True, text=True, cwd=work, env=env,
                         timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    assert not (work / "~").exists() and any((home / "x" / "renders").glob("renders-*.npz"))


# -- the capacity check ---------------------------------------------------------------------------------------------
Usage = namedtuple("Usage", "total used free")


def test_the_estimate_is_the_size_of_the_written_file(tmp_path):
    dm = SimDataModule(resolution=24, n_train=6, n_val=2, n_test=2, cache_dir=str(tmp_path), progress=False)
    dm.setup()
    written = sum(p.stat().st_size for p in tmp_path.glob("renders-*.npz"))
    estimate = sum(estimated_render_bytes(n, 24, dm.n_joints) for n in (6, 2, 2))
    assert 0.9 * written <= estimate <= 1.1 * written


def test_a_render_too_big_for_the_disk_is_refused_before_rendering(tmp_path, monkeypatch):
    monkeypatch.setattr(cache_module.shutil, "disk_usage", lambda p: Usage(2**30, 2**30 - 10 * 2**20, 10 * 2**20))
    dm = SimDataModule(resolution=100, n_train=500000, n_val=2000, n_test=2000, cache_dir=str(tmp_path / "c"),
                       progress=False)
    dm._render = lambda split: pytest.fail("rendered before the capacity check")
    with pytest.raises(ValueError, match=r"^rendering 504000 frames at 100x100 \(train, val, test\) needs about "
                                         r"\d+\.\d GB in the render cache .*/c; 10\.0 MB are free there: lower "
                                         r"data.n_train, data.n_val, data.n_test or data.resolution, or put the cache "
                                         r"on a larger disk") as info:
        dm.setup()
    assert "\n" not in str(info.value) and not (tmp_path / "c").exists()


def test_a_render_too_big_for_the_memory_is_refused_before_rendering(tmp_path, monkeypatch):
    monkeypatch.setattr(cache_module, "available_memory", lambda: 512 * 2**20)
    dm = SimDataModule(resolution=64, n_train=40000, n_val=10, n_test=10, cache_dir=None, progress=False)
    dm._render = lambda split: pytest.fail("rendered before the capacity check")
    with pytest.raises(ValueError, match=r"^rendering 40020 frames at 64x64 \(train, val, test\) needs about .* GB "
                                         r"of memory; 512\.0 MB are available: lower data.n_train"):
        dm.setup()


def test_only_the_splits_not_cached_count_against_the_disk(tmp_path, monkeypatch):
    dm = SimDataModule(resolution=16, n_train=4, n_val=2, n_test=2, cache_dir=str(tmp_path), progress=False)
    dm.setup()
    monkeypatch.setattr(cache_module.shutil, "disk_usage", lambda p: Usage(1, 1, 0))  # a full disk
    again = SimDataModule(resolution=16, n_train=4, n_val=2, n_test=2, cache_dir=str(tmp_path), progress=False)
    again.setup()  # everything cached: nothing to write
    np.testing.assert_array_equal(again.renders["test"].rgb, dm.renders["test"].rgb)


def test_a_small_real_disk_refuses_the_render_up_front(tmp_path):
    with mounted_tmpfs(tmp_path / "disk", "size=2m", "a 2 MB file system") as disk:
        res = subprocess.run([sys.executable, str(ROOT / "train.py"), *TINY, "data.n_train=4000", "logger=none",
                              f"paths.cache_dir={disk}", f"hydra.run.dir={tmp_path / 'run'}"],
                             capture_output=True, text=True, cwd=tmp_path, timeout=600)
        assert res.returncode == 2, res.stderr[-3000:]
        last = res.stderr.strip().splitlines()[-1]
        assert last.startswith("error: rendering 4016 frames at 32x32") and "MB are free there" in last, last
        assert shutil.disk_usage(disk).used < 2**20  # nothing was rendered into it

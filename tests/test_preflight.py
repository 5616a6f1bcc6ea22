"""train.py / evaluate.py check their overrides before Hydra does: one line and exit 2 for a bad one."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from selfmodel.config.preflight import check_overrides, single_runs

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (["noise=pepper"], "Could not find 'noise/pepper'; allowed: blur, gauss, none, random, sp"),
        (["noise.pp=0.1"], "Could not override 'noise.pp'"),
        (["-m", "noise=blur,pepper"], "Could not find 'noise/pepper'"),  # a bad value late in a sweep
        (["denoise=auto", "denoise/sp=mean"], "Could not find 'denoise/sp/mean'"),
        (["noise.p=["], "cannot read the override 'noise.p=['"),
    ],
)
def test_bad_overrides_are_named_in_one_line(argv, expected):
    line = check_overrides("config", argv)
    assert line is not None and expected in line and "\n" not in line


@pytest.mark.parametrize(
    "argv",
    [[], ["noise=sp", "noise.p=0.1"], ["-m", "noise=none,blur,sp", "pipeline=ffksm,ours"], ["+noise.pp=0.1"],
     ["noise=sp", "--cfg", "job"]],
)
def test_good_overrides_and_hydra_flags_pass(argv):
    assert check_overrides("config", argv) is None


def test_each_swept_value_is_tried_once():
    runs = single_runs(["noise=blur,sp,gauss", "seed=0,1", "data.resolution=32"])
    assert runs[0] == ["noise=blur", "seed=0", "data.resolution=32"]
    assert sorted(map(tuple, runs[1:])) == sorted([
        ("noise=sp", "seed=0", "data.resolution=32"), ("noise=gauss", "seed=0", "data.resolution=32"),
        ("noise=blur", "seed=1", "data.resolution=32"),
    ])


@pytest.mark.parametrize("script", ["train.py", "evaluate.py"])
def test_entry_points_exit_2_with_one_line(script, tmp_path):
    res = subprocess.run([sys.executable, str(ROOT / script), "noise=pepper"], cwd=tmp_path,
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 2
    allowed = "blur, gauss, none, random, sp"
    assert res.stderr.strip().splitlines() == [f"error: Could not find 'noise/pepper'; allowed: {allowed}"]
    assert not (tmp_path / "outputs").exists()  # nothing was written

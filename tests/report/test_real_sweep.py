"""A real two-job multirun through train.py, then the report gathers both jobs."""

import math
import os
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from selfmodel.report import make_report
from selfmodel.report.gather import gather
from tests.helpers import TINY

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow
def test_two_job_multirun_is_gathered(tmp_path):
    sweep = tmp_path / "sweep"
    cmd = [sys.executable, "train.py", "-m", "noise=none,sp", *TINY, f"paths.cache_dir={tmp_path / 'cache'}",
           f"hydra.sweep.dir={sweep}"]
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"), "OMP_NUM_THREADS": "1"}
    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]

    df = gather(sweep)
    assert len(df) == 2
    assert (df["status"] == "ok").all(), df[["job", "status", "error"]].to_string()
    jobs = df.set_index("noise")
    assert sorted(jobs.index) == ["none", "sp"]
    assert jobs.loc["none", "level"] == 0.0
    assert jobs.loc["sp", "level"] == 0.1  # conf/noise/sp.yaml's default, read from the resolved config
    assert set(df["model"]) == {"ffksm"} and set(df["background"]) == {"white"}
    assert set(df["pipeline"]) == {"none+color"}
    for key in ("test/mask_mse", "test/nn_mask_mse", "test/random_mask_mse", "test/train_mask_iou"):
        assert all(math.isfinite(v) for v in df[key]), key
    assert jobs.loc["none", "test/train_mask_iou"] == 1.0  # clean white background: the colour mask is exact

    assert set(df.attrs["per_pose"]) == set(df["job"])  # every job's test_per_pose.csv was read
    page = make_report(sweep)
    text = page.read_text()
    assert "mask_mse_sp" in text and f"{jobs.loc['sp', 'test/mask_mse']:.4g}" in text
    summary = pd.read_csv(sweep / "report" / "summary.csv").set_index("noise")
    # one seed, 8 test poses each: an interval over the poses around every mean, the ratio's too
    for noise in ("none", "sp"):
        assert summary.loc[noise, "mask_mse_lo"] <= summary.loc[noise, "mask_mse"] <= summary.loc[noise, "mask_mse_hi"]
    assert summary.loc["sp", "vs_clean_lo"] < summary.loc["sp", "vs_clean_hi"]
    assert (summary["seeds"] == 1).all()
    assert (sweep / "report" / "figures" / "masks_white.png").is_file()  # from the jobs' test_examples.npz

"""Issue 14, reproductions 3, 6, 8 and 11: a finished folder is never rewritten by a failed run or relabelled by
another config, a moved folder is recognised by content, a re-run keeps the whole CSV history and the total fit
time, metrics.json is strict JSON, and a sweep's exit code counts its failed jobs."""

import csv
import hashlib
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from selfmodel.run.common import finished_metrics
from selfmodel.run.config_check import ConfigError
from selfmodel.run.evaluate import evaluate
from selfmodel.run.folder import FolderInUseError, config_identity, folder_identity, strict_metrics, write_metrics
from selfmodel.run.train import train
from tests.helpers import TINY, compose_config

ROOT = Path(__file__).resolve().parents[2]


def _tree(folder: Path) -> dict[str, str]:
    """Every file's hash (Hydra's append-only train.log aside)."""
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file() and p.name != "train.log"}


def _csv_rows(folder: Path) -> list[dict]:
    with open(folder / "csv" / "metrics.csv", newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    out, cache = tmp_path_factory.mktemp("run"), tmp_path_factory.mktemp("cache")
    metrics = train(compose_config(out, cache, TINY))
    return out, cache, metrics


def test_identity_ignores_where_the_run_and_the_cache_are(finished, tmp_path):
    out, cache, _ = finished
    elsewhere = compose_config(tmp_path / "moved", tmp_path / "other_cache", TINY)
    assert folder_identity(out) == config_identity(elsewhere)
    ident = config_identity(elsewhere)
    assert "paths" not in ident and ident["logger"]["csv"]["save_dir"] == "${paths.output_dir}"
    assert ident["data"]["cache_dir"] == "${paths.cache_dir}/renders"
    assert config_identity(compose_config(tmp_path, tmp_path, TINY + ["seed=1"])) != ident


def test_a_failed_run_in_a_finished_folder_leaves_every_file_as_it_was(finished):
    out, cache, _ = finished
    before = _tree(out)
    with pytest.raises(ConfigError, match=r"^noise.p must be"):
        train(compose_config(out, cache, TINY + ["noise=sp", "noise.p=1.5"]))
    with pytest.raises(FolderInUseError, match=r"holds the results of a run of another config \(.*noise.p: None "
                                               r"-> 0.2.*nothing was written"):
        train(compose_config(out, cache, TINY + ["noise=sp", "noise.p=0.2"]))
    with pytest.raises(FolderInUseError):  # evaluate into a training run's folder is another config too
        evaluate(compose_config(out, cache, TINY + [f"ckpt_path={out / 'checkpoints' / 'last.ckpt'}"]))
    assert _tree(out) == before


def test_a_moved_run_folder_is_recognised_and_re_run_keeps_history_and_total_time(finished, tmp_path):
    out, cache, metrics = finished
    moved = tmp_path / "moved"
    shutil.copytree(out, moved)
    cfg = compose_config(moved, cache, TINY)
    assert finished_metrics(cfg, moved) == json.loads((out / "metrics.json").read_text())  # a re-run skips it
    (moved / "metrics.json").unlink()  # as if killed after its last checkpoint, before its results
    rows = _csv_rows(moved)
    again = train(cfg)  # resumes from its last checkpoint (at max_steps: nothing to fit)
    assert again["train/steps"] == metrics["train/steps"]
    assert again["time/fit_s"] >= metrics["time/fit_s"]  # the total, not the last part only
    assert again["test/mask_mse"] == pytest.approx(metrics["test/mask_mse"], rel=1e-5)
    after = _csv_rows(moved)
    assert len(after) >= len(rows) and [r["step"] for r in after[: len(rows)]] == [r["step"] for r in rows]
    assert len(rows) > 2


def test_metrics_json_is_strict_with_null_and_a_reason(tmp_path):
    written = write_metrics({"a": 1.0, "b": float("nan"), "c": float("inf"), "d/undefined": None,
                                       "e": float("nan"), "e/undefined": "no ground truth"}, tmp_path)
    text = (tmp_path / "metrics.json").read_text()
    strict = json.loads(text, parse_constant=lambda c: pytest.fail(f"non-strict JSON constant {c}"))
    assert strict == written and strict["b"] is None and strict["c"] is None and strict["a"] == 1.0
    assert strict["b/undefined"].startswith("NaN") and strict["c/undefined"].startswith("+infinite")
    assert strict["e/undefined"] == "no ground truth"
    assert strict_metrics({"x": 2}) == {"x": 2}


def test_a_run_with_undefined_scores_writes_strict_json(finished, tmp_path):
    _, cache, _ = finished
    # no corruption: every noisy frame equals its clean one, so the noisy PSNR is undefined
    cfg = compose_config(tmp_path, cache, ["model=denoise", "data.resolution=32", "data.n_train=40",
                                           "data.n_val=8", "data.n_test=8", "data.progress=false"])
    evaluate(cfg)
    on_disk = json.loads((tmp_path / "metrics.json").read_text(),
                         parse_constant=lambda c: pytest.fail(f"non-strict JSON constant {c}"))
    assert on_disk["test/psnr_noisy"] is None and "test/psnr_noisy/undefined" in on_disk


def _sweep(sweep_dir: Path, cache: Path, *overrides: str) -> subprocess.CompletedProcess:
    cmd = [sys.executable, str(ROOT / "train.py"), "-m", *TINY, f"paths.cache_dir={cache}",
           f"hydra.sweep.dir={sweep_dir}", "logger=none", *overrides]
    return subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=900)


def test_a_sweep_exits_with_its_failure_count_and_a_copied_sweep_is_recognised(tmp_path):
    sweep, cache = tmp_path / "sweep", tmp_path / "cache"
    res = _sweep(sweep, cache, "noise=sp", "noise.p=0.05,1.5,2.5")
    assert res.returncode == 2, res.stderr[-3000:]
    assert "2 job(s) failed" in res.stderr
    copy = tmp_path / "copied" / "sweep"
    shutil.copytree(sweep, copy)
    res = _sweep(copy, cache, "noise=sp", "noise.p=0.05")
    assert res.returncode == 0, res.stderr[-3000:]
    assert "already finished, skipped" in res.stdout


def test_the_report_reads_sweeps_whose_metrics_hold_nulls(tmp_path, capsys):
    from selfmodel.report.__main__ import main
    from tests.report.fake_sweep import write_job

    sweep = tmp_path / "sweep"
    for noise, level in (("none", None), ("sp", 0.1)):
        write_job(sweep / noise, noise=noise, level=level, pipeline="ffksm",
                  metrics={"test/mask_mse": 0.01, "test/nn_mask_mse": 0.02, "test/ee_error_m": None,
                           "test/ee_error_m/undefined": "NaN: no ground truth in this data"})
    assert main([f"sweep_dir={sweep}", f"out_dir={tmp_path / 'out'}"]) == 0
    assert "2 jobs: 2 ok" in capsys.readouterr().out

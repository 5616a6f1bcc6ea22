import json
import math
import os

import pytest

from selfmodel.report.gather import gather, parse_overrides
from tests.report.fake_sweep import ffksm_metrics, paper_sweep, write_job


@pytest.fixture
def sweep(tmp_path):
    paper_sweep(tmp_path)
    return tmp_path


def by_job(df):
    return {row["job"].rsplit("/", 1)[-1]: row for _, row in df.iterrows()}


def test_one_row_per_job_with_status(sweep):
    df = gather(sweep)
    assert len(df) == 6
    assert df["status"].value_counts().to_dict() == {"ok": 5, "failed": 1}
    jobs = by_job(df)
    assert jobs["4"]["status"] == "failed"
    assert jobs["4"]["error"] == "CUDA out of memory"  # first line only
    assert jobs["4"]["error_type"] == "RuntimeError"
    assert math.isnan(jobs["4"]["test/mask_mse"])
    assert jobs["3"]["test/mask_mse"] == pytest.approx(0.0054)
    assert jobs["3"]["task/trajectory_error_m"] == pytest.approx(0.015)
    assert jobs["0"]["job"] == "multirun/2026-01-01_00-00-00/0"


def test_axes_from_overrides_choices_and_config(sweep):
    jobs = by_job(gather(sweep))
    sp = jobs["1"]
    assert (sp["noise"], sp["level"], sp["pipeline"], sp["background"]) == ("sp", 0.1, "ffksm", "white")
    assert (sp["denoise"], sp["segment"], sp["model"], sp["variant"], sp["data"]) == (
        "none", "color", "ffksm", "intact", "sim")
    assert jobs["0"]["level"] == 0.0 and jobs["0"]["noise"] == "none"
    assert (jobs["3"]["denoise"], jobs["3"]["segment"], jobs["3"]["pipeline"]) == ("auto", "learned", "ours")
    assert (jobs["4"]["noise"], jobs["4"]["level"]) == ("blur", 2.0)
    # Job 5 has no Hydra choices and no background override: the _target_ class names the option.
    seg = jobs["5"]
    assert (seg["model"], seg["background"], seg["noise"]) == ("segmenter", "clutter", "random")
    assert math.isnan(seg["level"])
    assert seg["pipeline"] == "none+color"  # no pipeline given: "<denoise>+<segment>"


def test_level_and_pipeline_fallbacks(tmp_path):
    write_job(tmp_path / "a", noise="gauss", level=40.0, hydra_choices=False, pipeline="ffksm_denoised",
              pipeline_in_overrides=False, denoise="median", metrics=ffksm_metrics(0.01))
    # The option given on the command line wins over the config's class.
    write_job(tmp_path / "b", noise="gauss", extra_overrides=("background=photos",), seed=3,
              metrics=ffksm_metrics(0.01))
    jobs = by_job(gather(tmp_path))
    assert (jobs["a"]["noise"], jobs["a"]["level"]) == ("gauss", 40.0)
    assert jobs["a"]["pipeline"] == "ffksm_denoised"  # from the config's pipeline_name
    assert jobs["a"]["denoise"] == "median"
    assert jobs["b"]["level"] == 25.0  # from the config when no override names it
    assert jobs["b"]["background"] == "photos"
    assert jobs["b"]["seed"] == 3


def test_missing_unreadable_and_rerun_jobs(tmp_path):
    write_job(tmp_path / "running")
    bad = write_job(tmp_path / "broken")
    (bad / "metrics.json").write_text("{not json")
    rerun = write_job(tmp_path / "rerun", error="first try failed", metrics=ffksm_metrics(0.007))
    os.utime(rerun / "error.json", (1_000_000, 1_000_000))  # the error is older than the metrics
    stale = write_job(tmp_path / "stale", error="second try failed", metrics=ffksm_metrics(0.009))
    os.utime(stale / "metrics.json", (1_000_000, 1_000_000))
    jobs = by_job(gather(tmp_path))
    assert jobs["running"]["status"] == "missing"
    assert jobs["broken"]["status"] == "failed" and "metrics.json unreadable" in jobs["broken"]["error"]
    assert jobs["rerun"]["status"] == "ok" and jobs["rerun"]["test/mask_mse"] == pytest.approx(0.007)
    assert jobs["stale"]["status"] == "failed" and jobs["stale"]["error"] == "second try failed"


def test_nested_sweeps_are_walked(tmp_path):
    for date in ("2026-01-01_00-00-00", "2026-01-02_00-00-00"):
        for i, noise in enumerate(("none", "sp")):
            job = write_job(tmp_path / "multirun" / date / f"job-{i}", noise=noise,
                            metrics=ffksm_metrics(0.005))
            (job / "checkpoints").mkdir()
            (job / "checkpoints" / "metrics.json").write_text(json.dumps({"not": "a job"}))
    df = gather(tmp_path / "multirun")
    assert sorted(df["job"]) == [f"2026-01-0{d}_00-00-00/job-{i}" for d in (1, 2) for i in (0, 1)]
    assert (df["status"] == "ok").all()


def test_single_run_folder_is_one_job(tmp_path):
    write_job(tmp_path / "run", noise="sp", metrics=ffksm_metrics(0.02))
    df = gather(tmp_path / "run")
    assert list(df["job"]) == ["run"] and df.loc[0, "noise"] == "sp"


def test_refuses_missing_empty_foreign_and_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="sweep directory not found: .*nowhere"):
        gather(tmp_path / "nowhere")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match=r"sweep directory .*empty is empty; expected a Hydra sweep"):
        gather(tmp_path / "empty")
    foreign = tmp_path / "foreign"
    (foreign / "results").mkdir(parents=True)
    (foreign / "results" / "metrics.json").write_text(json.dumps({"test/mask_mse": 0.1}))
    (foreign / "notes.txt").write_text("hello")
    with pytest.raises(ValueError, match=r"foreign is not a sweep: no job folder"):
        gather(foreign)
    with pytest.raises(ValueError, match="notes.txt is a file, not a sweep directory"):
        gather(foreign / "notes.txt")


def test_parse_overrides():
    assert parse_overrides(["noise=sp", "+x.y=1", "++z=a=b", "~w", "bare"]) == {
        "noise": "sp", "x.y": "1", "z": "a=b"}
    assert parse_overrides(None) == {}

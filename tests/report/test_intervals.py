"""The report's 95 % intervals and claim marks, on cases with known answers: the bootstrap of a normal mean against
its closed form, paired ratios, and whole reports over sweeps with one seed and with three (per-pose files)."""

import json
import math

import numpy as np
import pandas as pd
import pytest

from selfmodel.report import make_report
from selfmodel.report import tables as T
from selfmodel.report.claims import claims_table
from selfmodel.report.gather import gather
from selfmodel.report.publish import log_to_wandb, summary_items
from selfmodel.report.stats import Interval, bootstrap_replicates, mark, mean_interval, ratio_interval
from selfmodel.report.study import study_tables
from tests.report.fake_sweep import write_job


def test_bootstrap_of_a_normal_mean_matches_its_closed_form():
    rng = np.random.default_rng(7)
    for n, sigma in ((400, 1.0), (2000, 0.01)):
        x = rng.normal(3.0, sigma, n)
        half = 1.96 * x.std(ddof=1) / math.sqrt(n)
        iv = mean_interval([x], n_boot=4000, seed=0)
        assert iv.estimate == pytest.approx(x.mean())
        assert iv.lo == pytest.approx(x.mean() - half, abs=0.1 * half)
        assert iv.hi == pytest.approx(x.mean() + half, abs=0.1 * half)


def test_two_level_bootstrap_spans_the_seeds_and_is_reproducible():
    # three seeds whose means differ by far more than their poses spread: the interval is about the seeds'
    rng = np.random.default_rng(0)
    groups = [m + rng.normal(0, 1e-4, 300) for m in (0.004, 0.005, 0.006)]
    iv = mean_interval(groups)
    assert iv.estimate == pytest.approx(0.005, abs=2e-5)
    assert 0.0039 < iv.lo < 0.0047 and 0.0053 < iv.hi < 0.0061
    assert mean_interval(groups) == iv  # same input, same numbers
    one = mean_interval(groups[:1])  # one seed: the poses alone, far narrower
    assert one.hi - one.lo < (iv.hi - iv.lo) / 10
    assert bootstrap_replicates(groups, n_boot=50).shape == (50, 1)
    assert not mean_interval([np.array([0.3])]).defined  # one number in all: no interval


def test_paired_ratio_cancels_what_the_poses_share():
    rng = np.random.default_rng(1)
    den = [rng.lognormal(-5, 1.0, 200) for _ in range(3)]
    num = [2.0 * d for d in den]
    iv = ratio_interval(num, den)
    assert (iv.estimate, iv.lo, iv.hi) == pytest.approx((2.0, 2.0, 2.0))
    apart = ratio_interval(num, den, pair=False)
    assert apart.lo < 1.9 and apart.hi > 2.1 and apart.estimate == pytest.approx(2.0)


def test_marks():
    assert mark(Interval(4.0, 3.5, 4.5), 3, 5) == "holds"
    assert mark(Interval(1.5, 1.3, 1.7), 3, 5) == "fails"
    assert mark(Interval(3.1, 2.8, 3.4), 3, 5) == "tie"
    assert mark(Interval(1.1, math.nan, math.nan), high=1.2) == "no interval"


def fake_grid(root, seeds, ours_sp_scale, poses=200):
    """ffksm and ours, clean and s&p 0.1, on the white wall, one job per seed, per-pose errors written.

    Known answers: ffksm's s&p errors are 4x its clean ones pose by pose (6x in 3-D), ours'
    ``ours_sp_scale[seed]`` x; ours clean is 0.9x ffksm clean; the NN baseline 2x ffksm clean."""
    for seed in seeds:
        rng = np.random.default_rng(100 + seed)
        base = 0.004 + 0.001 * seed + rng.gamma(4.0, 0.0005, poses)
        chamfer = 0.002 + rng.gamma(4.0, 0.0002, 10)
        cells = {("ffksm", "none"): (base, 1.0), ("ffksm", "sp"): (4.0 * base, 6.0),
                 ("ours", "none"): (0.9 * base, 1.0), ("ours", "sp"): (0.9 * ours_sp_scale[seed] * base, 1.1)}
        for (pipeline, noise), (mse, rise_3d) in cells.items():
            write_job(root / f"{pipeline}-{noise}-{seed}", noise=noise, level=0.1 if noise == "sp" else None,
                      pipeline=pipeline, seed=seed,
                      per_pose={"mask_mse": mse, "nn_mask_mse": 2.0 * base, "random_mask_mse": 6.0 * base,
                                "mask_mse_vs_pipeline": 1.5 * mse, "nn_mask_mse_vs_pipeline": 3.0 * base,
                                "chamfer_l2": rise_3d * chamfer, "point_mse": rise_3d * chamfer / 10})
    return root


def _claim(claims, name, noise="sp"):
    rows = claims[(claims["claim"] == name) & (claims["noise"] == noise)]
    assert len(rows) == 1, (name, claims)
    return rows.iloc[0]


def test_report_over_one_seed(tmp_path):
    df = gather(fake_grid(tmp_path / "sweep", [0], {0: 1.1}))
    main = T.main_table(df).set_index(["pipeline", "noise"])
    assert (main["seeds"] == 1).all() and (main["n"] == 1).all()
    ffksm_sp = main.loc[("ffksm", "sp")]
    assert ffksm_sp["vs_clean"] == pytest.approx(4.0)
    assert ffksm_sp["vs_clean_lo"] == pytest.approx(4.0) and ffksm_sp["vs_clean_hi"] == pytest.approx(4.0)
    assert ffksm_sp["mask_mse_lo"] < ffksm_sp["mask_mse"] < ffksm_sp["mask_mse_hi"]  # over the 200 poses
    assert ffksm_sp["chamfer_vs_clean"] == pytest.approx(6.0) and ffksm_sp["point_mse_vs_clean"] == pytest.approx(6.0)
    assert main.loc[("ours", "none"), "ratio_nn"] == pytest.approx(0.45)
    assert main.loc[("ours", "sp"), "vs_clean_pipeline"] == pytest.approx(1.1)
    claims = claims_table(T.main_table(df), T.ok_rows(df), df.attrs["per_pose"])
    assert _claim(claims, "noise_raises_ffksm")["mark"] == "holds"
    assert _claim(claims, "noise_raises_ffksm_3d")["mark"] == "fails"  # 6x, above the paper's 3-5x
    assert _claim(claims, "ours_within_1.2")["mark"] == "holds"
    beats = _claim(claims, "ours_beats_ffksm")
    assert beats["estimate"] == pytest.approx(0.9 * 1.1 / 4) and beats["mark"] == "holds"
    assert _claim(claims, "ours_beats_ffksm", "none")["estimate"] == pytest.approx(0.9)
    assert set(claims["seeds"]) == {1}


def test_report_over_three_seeds_and_its_files_carry_the_same_numbers(tmp_path):
    sweep = fake_grid(tmp_path / "sweep", [0, 1, 2], {0: 1.1, 1: 1.25, 2: 1.3})
    df = gather(sweep)
    tables = study_tables(df)
    main = tables.main.set_index(["pipeline", "noise"])
    assert (main["seeds"] == 3).all() and "mask_mse_std" in main
    ours_sp = main.loc[("ours", "sp")]
    # seeds rise 1.1x, 1.25x and 1.3x: the interval spans them, so ours' 1.2x is not settled
    assert 1.1 <= ours_sp["vs_clean_lo"] < 1.2 < ours_sp["vs_clean_hi"] <= 1.3
    assert _claim(tables.claims, "ours_within_1.2")["mark"] == "tie"
    assert _claim(tables.claims, "noise_raises_ffksm")["mark"] == "holds"  # 4x in every seed, pose by pose
    clean = main.loc[("ffksm", "none")]
    seed_means = [0.004 + 0.001 * s + 0.002 for s in range(3)]  # gamma(4, 0.0005) has mean 0.002
    assert clean["mask_mse"] == pytest.approx(np.mean(seed_means), rel=0.05)
    assert clean["mask_mse_lo"] < seed_means[1] < clean["mask_mse_hi"]

    page = make_report(sweep)
    out = sweep / "report"
    summary = pd.read_csv(out / "summary.csv")
    assert summary["vs_clean_hi"].tolist() == pytest.approx(tables.main["vs_clean_hi"].tolist())
    assert summary["seeds"].tolist() == [3, 3, 3, 3]
    claims = pd.read_csv(out / "claims.csv")
    assert claims["mark"].tolist() == tables.claims["mark"].tolist()
    text = page.read_text()
    assert T.interval_text(ours_sp["vs_clean"], ours_sp["vs_clean_lo"], ours_sp["vs_clean_hi"]) in text
    assert "Seeds per cell: <b>3</b>" in text and "Claims at 95 %" in text
    for name in ("level_sp", "baselines", "denoise_bars", "morphology_white"):
        assert (out / "figures" / f"{name}.png").is_file(), name

    # wandb: the same main table and claims (the Table files of an offline run), the same summary numbers
    run = log_to_wandb(tables, "test-report", tmp_path / "wb")
    logged = {}
    for path in (run / "files" / "media" / "table" / "report").glob("*.table.json"):
        obj = json.loads(path.read_text())
        logged[path.name.split("_")[0]] = pd.DataFrame(obj["data"], columns=obj["columns"])
    assert logged["main"]["vs_clean_hi"].tolist() == pytest.approx(summary["vs_clean_hi"].tolist())
    assert logged["claims"]["mark"].tolist() == claims["mark"].tolist()
    items = summary_items(tables)
    assert items["ours/white/sp/0.1/vs_clean_hi"] == pytest.approx(ours_sp["vs_clean_hi"])
    assert items["claim/ours_within_1.2/white/sp/0.1/mark"] == "tie"


def test_where_ffksms_rise_reaches_3x_under_each_protocol(tmp_path):
    # a level sweep: against the truth FFKSM rises 2x, 3.5x, 5x at p 0.05, 0.1, 0.2; against its own noisy
    # masks twice as much (4x, 7x, 10x): the second protocol reaches 3x at a lower level
    rng = np.random.default_rng(3)
    base = 0.004 + rng.gamma(4.0, 0.0005, 300)
    for level, rise in ((None, 1.0), (0.05, 2.0), (0.1, 3.5), (0.2, 5.0)):
        pipe = 1.0 if level is None else 2.0
        write_job(tmp_path / f"l{level}", noise="sp" if level else "none", level=level, pipeline="ffksm",
                  per_pose={"mask_mse": rise * base, "nn_mask_mse": 2 * base,
                            "mask_mse_vs_pipeline": pipe * rise * base, "nn_mask_mse_vs_pipeline": 2 * base})
    table = study_tables(gather(tmp_path)).crossings.set_index("protocol")
    truth, own = table.loc["clean truth"], table.loc["pipeline masks"]
    assert (truth["reached_at"], truth["settled_at"], truth["up_to"]) == (0.1, 0.1, 0.2)
    assert truth["rise_at_top"] == pytest.approx(5.0)
    assert (own["reached_at"], own["settled_at"]) == (0.05, 0.05) and own["rise_at_top"] == pytest.approx(10.0)

import math

import pandas as pd
import pytest

from selfmodel.report import figures as F
from selfmodel.report import tables as T
from selfmodel.report.gather import gather
from tests.report.fake_sweep import SEGMENTER_METRICS, ffksm_metrics, paper_sweep, write_job


@pytest.fixture
def df(tmp_path):
    return gather(paper_sweep(tmp_path))


def series(ax) -> dict[str, tuple[list, list]]:
    """label -> (x, y) of every errorbar line of an axes."""
    return {c.get_label(): (list(c.lines[0].get_xdata()), list(c.lines[0].get_ydata())) for c in ax.containers
            if hasattr(c, "has_xerr")}


def hlines(ax) -> dict[str, float]:
    return {line.get_label(): line.get_ydata()[0] for line in ax.get_lines()
            if not line.get_label().startswith("_")}


def test_main_table_ratios_to_clean(df):
    table = T.main_table(df)
    assert list(table["pipeline"]) == ["ffksm", "ffksm", "ours", "ours"]
    assert list(table["noise"]) == ["none", "sp", "none", "sp"]
    assert table["vs_clean"].tolist() == pytest.approx([1.0, 4.0, 1.0, 1.125])
    assert table["mask_mse"].tolist() == pytest.approx([0.005, 0.02, 0.0048, 0.0054])
    assert "mask_mse_std" not in table  # one job per cell
    assert "chamfer_l2" not in table  # no job wrote it


def test_pipelines_side_by_side(df):
    side = T.by_pipeline(T.main_table(df), "vs_clean")
    assert list(side.columns) == ["background", "noise", "level", "ffksm", "ours"]
    assert side["noise"].tolist() == ["none", "sp"]
    assert side[["ffksm", "ours"]].values.tolist() == [[1.0, 1.0], pytest.approx([4.0, 1.125])]
    assert T.by_pipeline(T.main_table(df), "chamfer_l2").empty


def test_three_d_error_gets_its_own_ratio_to_clean(tmp_path):
    write_job(tmp_path / "c", pipeline="ffksm", metrics=ffksm_metrics(0.004, **{"test/chamfer_l2": 0.003}))
    write_job(tmp_path / "n", noise="sp", level=0.1, pipeline="ffksm",
              metrics=ffksm_metrics(0.006, **{"test/chamfer_l2": 0.015}))
    table = T.main_table(gather(tmp_path))
    assert table["vs_clean"].tolist() == pytest.approx([1.0, 1.5])
    assert table["chamfer_vs_clean"].tolist() == pytest.approx([1.0, 5.0])


def test_seeds_are_averaged_with_std(tmp_path):
    for seed, mse in ((0, 0.004), (1, 0.006)):
        write_job(tmp_path / f"c{seed}", seed=seed, pipeline="ffksm", metrics=ffksm_metrics(mse))
    write_job(tmp_path / "n", noise="sp", level=0.2, pipeline="ffksm", metrics=ffksm_metrics(0.015))
    table = T.main_table(gather(tmp_path))
    assert table["n"].tolist() == [2, 1]
    assert table["mask_mse"].tolist() == pytest.approx([0.005, 0.015])
    assert table["mask_mse_std"].iloc[0] == pytest.approx(math.sqrt(2) * 0.001)
    assert table["vs_clean"].tolist() == pytest.approx([1.0, 3.0])


def test_segmentation_and_mask_tables(df):
    seg = T.segmentation_table(df).set_index(["background", "corruption"])
    assert seg.loc[("photos", "clean"), ["color_iou", "learned_iou"]].tolist() == [0.19, 0.69]
    assert seg.loc[("clutter_unseen", "sp"), ["color_f1", "learned_f1"]].tolist() == [0.27, 0.80]
    assert seg.loc[("clutter (trained)", "random"), "learned_iou"] == 0.81
    masks = T.pipeline_mask_table(df)
    assert list(masks.columns) == ["background", "noise", "level", "ffksm", "ours"]
    assert masks[masks["noise"] == "sp"][["ffksm", "ours"]].values.tolist() == [[0.26, 0.93]]


def test_denoise_and_task_tables(tmp_path, df):
    for name, psnr in (("none", 15.0), ("median", 28.0)):
        write_job(tmp_path / f"d-{name}", model="denoise", noise="sp", level=0.1, denoise=name,
                  metrics={"test/psnr_noisy": 15.0, "test/psnr": psnr, "test/boundary_f1": 0.7})
    den = T.denoise_table(gather(tmp_path))
    assert den.set_index("denoise")["psnr"].to_dict() == {"none": 15.0, "median": 28.0}
    assert "ssim" not in den
    tasks = T.task_table(df)
    assert tasks["pipeline"].tolist() == ["ours", "ours"]
    assert tasks["trajectory_error_m"].tolist() == pytest.approx([0.012, 0.015])


def test_mask_mse_figure_lines_and_baselines(df):
    figs = F.mask_mse_figures(df)
    assert list(figs) == ["mask_mse_sp"]  # the failed blur job draws nothing
    (ax,) = figs["mask_mse_sp"].axes
    lines = series(ax)
    assert lines["ffksm"][0] == pytest.approx([0.0, 0.1])
    assert lines["ffksm"][1] == pytest.approx([0.005, 0.02])
    assert lines["ours"][1] == pytest.approx([0.0048, 0.0054])
    # Baselines come from the clean jobs (NN 0.010, random 0.030), not the noisy job's 0.030 / 0.060.
    assert hlines(ax) == pytest.approx({"NN baseline (clean)": 0.010, "random baseline (clean)": 0.030})
    assert ax.get_xlabel() == "salt-and-pepper p"
    assert F.figure_png(figs["mask_mse_sp"]).startswith(b"\x89PNG")


def test_figure_per_corruption_and_panel_per_background(tmp_path):
    for bg in ("white", "clutter"):
        write_job(tmp_path / f"{bg}-0", background=bg, pipeline="ours", metrics=ffksm_metrics(0.005))
        for i, sigma in enumerate((10.0, 25.0)):
            write_job(tmp_path / f"{bg}-g{i}", noise="gauss", level=sigma, background=bg, pipeline="ours",
                      metrics=ffksm_metrics(0.005 + sigma / 1000))
        write_job(tmp_path / f"{bg}-b", noise="blur", level=2.0, background=bg, pipeline="ours",
                  metrics=ffksm_metrics(0.009))
    figs = F.mask_mse_figures(gather(tmp_path))
    assert list(figs) == ["mask_mse_blur", "mask_mse_gauss"]
    axes = figs["mask_mse_gauss"].axes
    assert [ax.get_title() for ax in axes] == ["Gaussian noise, clutter background",
                                               "Gaussian noise, white background"]
    assert series(axes[0])["ours"] == (pytest.approx([0, 10, 25]), pytest.approx([0.005, 0.015, 0.030]))


def test_figures_skip_what_is_missing(tmp_path):
    write_job(tmp_path / "seg", model="segmenter", noise="random", background="clutter",
              metrics=SEGMENTER_METRICS)
    df = gather(tmp_path)
    assert F.mask_mse_figures(df) == {}
    assert T.main_table(df).empty and T.task_table(df).empty
    assert F.task_figure(T.task_table(df)) is None
    fig = F.segmentation_figure(T.segmentation_table(df))
    iou_ax = fig.axes[0]
    heights = {c.get_label(): [round(b.get_height(), 2) for b in c] for c in iou_ax.containers}
    # Bars sorted by background / corruption: clutter (trained) / random, clutter_unseen / sp, photos / clean.
    assert heights == {"colour threshold": [0.31, 0.16, 0.19], "learned": [0.81, 0.67, 0.69]}


def test_a_one_scene_recording_is_its_own_background_with_a_camera(tmp_path):
    for name, background in (("w", "white"), ("s", "scene"), ("r", "scene_recording")):
        write_job(tmp_path / name, background=background, camera=None if background == "white" else "none",
                  noise="none", pipeline="ours", extra_overrides=(f"background={background}",),
                  metrics=ffksm_metrics(0.005))
    df = gather(tmp_path).set_index("job")
    assert df["background"].to_dict() == {"r": "scene_recording", "s": "scene", "w": "white"}
    assert df.loc["r", "camera"] == "none" and df.loc["s", "camera"] == "none" and pd.isna(df.loc["w", "camera"])


def test_scene_jobs_are_kept_apart_by_their_camera(tmp_path):
    # ours on the white wall and in scenes with the configured camera and with one fixed camera: the two scene
    # settings are two rows, each its own clean reference; a white+scene sweep of one setting shows no column.
    for name, background, camera, noise, mse in (
        ("w0", "white", None, "none", 0.004), ("w1", "white", None, "sp", 0.005),
        ("n0", "scene", "none", "none", 0.006), ("n1", "scene", "none", "sp", 0.009),
        ("f0", "scene", "fixed", "none", 0.010), ("f1", "scene", "fixed", "sp", 0.012),
    ):
        write_job(tmp_path / name, background=background, camera=camera, noise=noise,
                  level=0.1 if noise == "sp" else None, pipeline="ours",
                  metrics=ffksm_metrics(mse, **{"task/trajectory_error_m": 2 * mse}))
    df = gather(tmp_path)
    cameras = dict(zip(df["job"], df["camera"], strict=True))
    assert {j: c for j, c in cameras.items() if not pd.isna(c)} == {
        "f0": "fixed", "f1": "fixed", "n0": "none", "n1": "none"}
    assert pd.isna(cameras["w0"]) and pd.isna(cameras["w1"])
    table = T.main_table(df)
    scene = table[table["background"] == "scene"]
    assert list(zip(scene["camera"], scene["noise"], strict=True)) == [
        ("fixed", "none"), ("fixed", "sp"), ("none", "none"), ("none", "sp")]
    assert scene["vs_clean"].tolist() == pytest.approx([1.0, 1.2, 1.0, 1.5])
    assert T.main_table(df)["n"].tolist() == [1] * 6  # nothing averaged across cameras
    side = T.by_pipeline(table, "mask_mse")
    assert side["ours"].tolist() == pytest.approx([0.010, 0.012, 0.006, 0.009, 0.004, 0.005])

    one = gather(tmp_path)
    one = one[one["camera"] != "fixed"]
    assert "camera" not in T.main_table(one)

    # The figures keep them apart too: one line per camera in the scene panel, one bar group per camera.
    scene_ax, white_ax = F.mask_mse_figures(df)["mask_mse_sp"].axes
    assert scene_ax.get_title().endswith("scene background")
    lines = series(scene_ax)
    assert set(lines) == {"ours (camera=fixed)", "ours (camera=none)"}
    assert lines["ours (camera=fixed)"][1] == pytest.approx([0.010, 0.012])
    assert lines["ours (camera=none)"][1] == pytest.approx([0.006, 0.009])
    assert set(series(white_ax)) == {"ours"}
    (bars,) = [ax for ax in F.task_figure(T.task_table(df)).axes if ax.get_visible()]
    ticks = [t.get_text() for t in bars.get_xticklabels()]
    assert ticks == ["scene (camera=fixed) none", "scene (camera=fixed) sp 0.1", "scene (camera=none) none",
                     "scene (camera=none) sp 0.1", "white none", "white sp 0.1"]
    assert [round(b.get_height(), 3) for b in bars.containers[0]] == [0.02, 0.024, 0.012, 0.018, 0.008, 0.01]


def test_scene_camera_read_from_an_unresolved_config(tmp_path):
    # A job whose saved config keeps conf/background/scene.yaml's interpolation: the model's scene_camera.
    write_job(tmp_path / "s", background="scene", camera="${oc.select:model.scene_camera,none}",
              model="segmenter", extra_overrides=("model.scene_camera=per_frame",), metrics=SEGMENTER_METRICS)
    write_job(tmp_path / "o", background="scene", extra_overrides=("background.camera_jitter=fixed",),
              metrics=ffksm_metrics(0.01))
    write_job(tmp_path / "u", background="scene", camera="${oc.select:model.scene_camera,none}",
              metrics=ffksm_metrics(0.01))
    df = gather(tmp_path)
    assert dict(zip(df["job"], df["camera"], strict=True)) == {"o": "fixed", "s": "per_frame", "u": "none"}

"""The paper's figures with their 95 % intervals, drawn from the main table (:func:`selfmodel.report.tables.main_table`)
and the jobs' example frames: the baseline bar chart, noisy against denoised bars per corruption, the rise over
the clean error against the level under each scoring protocol, the 3-D errors (Chamfer-L2 beside point MSE), and
mask grids per background. Every function returns ``{name: Figure}`` (nothing when the sweep has no data for it).
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from selfmodel.ffksm.per_pose import read_examples
from selfmodel.report.figures import LEVEL_LABEL, TITLE, new_figure
from selfmodel.report.gather import job_folder
from selfmodel.report.tables import NOISE_ORDER, PIPELINE_ORDER, SOME_JOBS_AXES, ok_rows

PROTOCOLS = (("vs_clean", "against the clean truth"), ("vs_clean_pipeline", "against its own pipeline's masks"))


def _ordered(values, order) -> list:
    known = {name: i for i, name in enumerate(order)}
    return sorted(values, key=lambda v: (known.get(v, len(order)), str(v)))


def _errors(rows: pd.DataFrame, column: str) -> np.ndarray | None:
    """(2, N) distances from each estimate down to ``_lo`` and up to ``_hi`` (0 where undefined), or None."""
    lo, hi = f"{column}_lo", f"{column}_hi"
    if lo not in rows or rows[lo].isna().all():
        return None
    est = rows[column].to_numpy(float)
    down = np.nan_to_num(est - rows[lo].to_numpy(float), nan=0.0).clip(min=0)
    up = np.nan_to_num(rows[hi].to_numpy(float) - est, nan=0.0).clip(min=0)
    return np.stack([down, up])


def _bars(ax, groups: list[str], series: dict[str, tuple[list[float], np.ndarray | None]]) -> None:
    """Grouped bars, one colour per series, each with its interval as an error bar."""
    x = np.arange(len(groups))
    width = 0.8 / max(len(series), 1)
    for i, (name, (values, err)) in enumerate(series.items()):
        bars = ax.bar(x + (i - (len(series) - 1) / 2) * width, values, width, yerr=err, capsize=2, label=name)
        ax.bar_label(bars, fmt="%.3g", fontsize=6, padding=2)
    ax.set_xticks(x, groups, rotation=20, ha="right", fontsize=8)
    ax.grid(alpha=0.3, axis="y")


def _level_label(noise: str, level: float) -> str:
    return "clean" if noise == "none" else f"{noise} {level:g}"


def _cells(main: pd.DataFrame) -> pd.DataFrame:
    """The main table with one scene camera (the first) where it has several, cells ordered by corruption."""
    for col in SOME_JOBS_AXES:
        if col in main and main[col].dropna().nunique() > 1:
            first = sorted(main[col].dropna().unique())[0]
            main = main[main[col].isna() | (main[col] == first)]
    rank = {n: i for i, n in enumerate(NOISE_ORDER)}
    return main.assign(_r=main["noise"].map(lambda n: rank.get(n, 99))).sort_values(["_r", "level"]).drop(
        columns="_r")


def _pick(rows: pd.DataFrame, column: str) -> tuple[float, np.ndarray | None]:
    if rows.empty or column not in rows or rows[column].isna().all():
        return math.nan, None
    row = rows.iloc[[0]]
    err = _errors(row, column)
    return float(row[column].iloc[0]), None if err is None else err[:, :1]


def baseline_bars(main: pd.DataFrame) -> dict[str, Figure]:
    """The baseline bar chart: clean-image mask MSE of FFKSM and ours beside the nearest-neighbour and random
    baselines (built from ours' masks, else FFKSM's), one group per background."""
    clean = _cells(main[main["noise"] == "none"]) if not main.empty else main
    if clean.empty or not clean["pipeline"].isin(["ffksm", "ours"]).any():
        return {}
    backgrounds = sorted(clean["background"].dropna().unique())
    names = [p for p in ("ffksm", "ours") if (clean["pipeline"] == p).any()]
    series: dict[str, tuple[list[float], list]] = {}
    for label, pipeline, column in [*((p, p, "mask_mse") for p in names), ("NN", None, "nn_mse"),
                                    ("random", None, "random_mse")]:
        values, errs = [], []
        for bg in backgrounds:
            here = clean[clean["background"] == bg]
            source = here[here["pipeline"] == (pipeline or ("ours" if (here["pipeline"] == "ours").any()
                                                           else "ffksm"))]
            v, e = _pick(source, column)
            values.append(v)
            errs.append(np.zeros((2, 1)) if e is None else e)
        series[label] = (values, np.concatenate(errs, axis=1))
    fig = new_figure(max(6.5, 1.6 * len(backgrounds) + 2.5), 3.8)
    ax = fig.subplots()
    _bars(ax, backgrounds, series)
    ax.set_ylabel("test mask MSE (clean images)")
    ax.set_title("Self-models against the nearest-neighbour and random baselines", fontsize=9)
    ax.legend(fontsize=8)
    return {"baselines": fig}


def denoise_bars(main: pd.DataFrame) -> dict[str, Figure]:
    """Noisy against denoised: per background, the mask MSE of every corrupted cell for FFKSM on the noisy
    image, with the matched filter, and ours without and with its filters."""
    shown = [p for p in ("ffksm", "ffksm_denoised", "ours_no_denoise", "ours") if (main["pipeline"] == p).any()] \
        if not main.empty else []
    noisy = _cells(main[(main["noise"] != "none") & main["pipeline"].isin(shown)]) if shown else main
    if noisy.empty or len(shown) < 2:
        return {}
    backgrounds = sorted(noisy["background"].dropna().unique())
    fig = new_figure(max(6.0, 0.9 * noisy[["noise", "level"]].drop_duplicates().shape[0] * len(shown) / 2 + 3),
                     3.4 * len(backgrounds))
    axes = np.atleast_1d(fig.subplots(len(backgrounds), 1, squeeze=False)[:, 0])
    for ax, bg in zip(axes, backgrounds, strict=True):
        here = noisy[noisy["background"] == bg]
        cells = list(dict.fromkeys(zip(here["noise"], here["level"], strict=True)))
        series = {}
        for pipeline in shown:
            values, errs = [], []
            for noise, level in cells:
                v, e = _pick(here[(here["pipeline"] == pipeline) & (here["noise"] == noise)
                                  & (here["level"] == level)], "mask_mse")
                values.append(v)
                errs.append(np.zeros((2, 1)) if e is None else e)
            series[pipeline] = (values, np.concatenate(errs, axis=1))
        _bars(ax, [_level_label(n, v) for n, v in cells], series)
        ax.set_ylabel("test mask MSE")
        ax.set_title(f"Noisy against denoised, {bg} background", fontsize=10)
        ax.legend(fontsize=7)
    return {"denoise_bars": fig}


def protocol_curves(main: pd.DataFrame) -> dict[str, Figure]:
    """For each corruption type: the mask MSE over the same pipeline's clean-image MSE against the level, one
    row per scoring protocol (the clean truth; the masks the pipeline makes of the corrupted test images), one
    panel per background, a line per pipeline with its intervals, and the paper's 3x and the 1.2x goal dashed.
    Keys ``level_<corruption>``."""
    if main.empty or "vs_clean" not in main:
        return {}
    protocols = [(c, t) for c, t in PROTOCOLS if c in main and main[c].notna().any()]
    if not protocols:  # no clean cell to divide by
        return {}
    main = _cells(main)
    figures = {}
    for kind in [k for k in ("blur", "sp", "gauss") if (main["noise"] == k).any()]:
        rows = main[main["noise"].isin([kind, "none"])]
        backgrounds = sorted(rows["background"].dropna().unique())
        fig = new_figure(4.4 * len(backgrounds) + 0.6, 3.3 * len(protocols))
        axes = fig.subplots(len(protocols), len(backgrounds), squeeze=False)
        for r, (column, title) in enumerate(protocols):
            for c, bg in enumerate(backgrounds):
                ax = axes[r, c]
                panel = rows[rows["background"] == bg]
                for pipeline in _ordered(panel["pipeline"].dropna().unique(), PIPELINE_ORDER):
                    line = panel[panel["pipeline"] == pipeline].sort_values("level")
                    err = _errors(line, column)
                    ax.errorbar(line["level"].to_numpy(float), line[column].to_numpy(float), yerr=err,
                                marker="o", capsize=3, label=pipeline)
                ax.axhline(3.0, color="0.4", linestyle=":", linewidth=1, label="3x (paper)")
                ax.axhline(1.2, color="0.4", linestyle="--", linewidth=1, label="1.2x (goal)")
                ax.set_title(f"{TITLE.get(kind, kind)}, {bg}: {title}", fontsize=9)
                ax.set_xlabel(LEVEL_LABEL.get(kind, kind))
                ax.set_ylabel("mask MSE / clean mask MSE")
                ax.grid(alpha=0.3)
                ax.legend(fontsize=7)
        figures[f"level_{kind}"] = fig
    return figures


def morphology_bars(main: pd.DataFrame) -> dict[str, Figure]:
    """The 3-D body: Chamfer-L2 beside point MSE (m²) per corruption cell, bars per pipeline, one figure per
    background (``morphology_<background>``)."""
    if main.empty or "chamfer_l2" not in main or "point_mse" not in main:
        return {}
    main = _cells(main[main["chamfer_l2"].notna()])
    figures = {}
    for bg in sorted(main["background"].dropna().unique()):
        here = main[main["background"] == bg]
        cells = list(dict.fromkeys(zip(here["noise"], here["level"], strict=True)))
        pipelines = _ordered(here["pipeline"].dropna().unique(), PIPELINE_ORDER)
        fig = new_figure(2 * max(4.5, 0.5 * len(cells) * len(pipelines) + 2), 3.6)
        for ax, (column, label) in zip(fig.subplots(1, 2), (("chamfer_l2", "Chamfer-L2 (m²)"),
                                                            ("point_mse", "point MSE (m²)")), strict=True):
            series = {}
            for pipeline in pipelines:
                values, errs = [], []
                for noise, level in cells:
                    v, e = _pick(here[(here["pipeline"] == pipeline) & (here["noise"] == noise)
                                      & (here["level"] == level)], column)
                    values.append(v)
                    errs.append(np.zeros((2, 1)) if e is None else e)
                series[pipeline] = (values, np.concatenate(errs, axis=1))
            _bars(ax, [_level_label(n, v) for n, v in cells], series)
            ax.set_ylabel(label)
            ax.set_title(f"3-D body, {bg} background: {label}", fontsize=9)
            ax.legend(fontsize=7)
        figures[f"morphology_{bg}"] = fig
    return figures


def _example(df: pd.DataFrame, rows: pd.DataFrame) -> dict | None:
    """The example frames of the lowest-seed job among ``rows`` that has them."""
    root = df.attrs.get("sweep_dir")
    if root is None:
        return None
    for _, row in rows.sort_values("seed", key=lambda s: s.astype(str)).iterrows():
        found = read_examples(job_folder(root, row["job"]))
        if found is not None and len(found["image"]):
            return found
    return None


def mask_grids(df: pd.DataFrame) -> dict[str, Figure]:
    """Mask grids per background (``masks_<background>``): one row per corruption cell, the first test pose's
    corrupted image, the colour threshold's mask of it (FFKSM's pipeline), the learned segmenter's (ours, after
    its filters) and the true mask; from the jobs' ``test_examples.npz``."""
    rows = ok_rows(df, needs="test/mask_mse")
    if rows.empty or df.attrs.get("sweep_dir") is None:
        return {}
    learned = [p for p in ("ours", "ours_nlm", "ours_no_denoise") if (rows["pipeline"] == p).any()]
    columns = [("colour threshold", "ffksm")] + ([(f"learned ({learned[0]})", learned[0])] if learned else [])
    figures = {}
    for bg in sorted(rows["background"].dropna().unique()):
        here = rows[rows["background"] == bg]
        rank = {n: i for i, n in enumerate(NOISE_ORDER)}
        cells = sorted(set(zip(here["noise"], here["level"], strict=True)), key=lambda c: (rank.get(c[0], 99), c[1]))
        grid = []
        for noise, level in cells:
            cell = here[(here["noise"] == noise) & (here["level"] == level)]
            shown = {name: _example(df, cell[cell["pipeline"] == p]) for name, p in columns}
            base = next((e for e in shown.values() if e is not None), None) or _example(df, cell)
            if base is not None:
                grid.append((_level_label(noise, level), base, shown))
        if not grid:
            continue
        titles = ["image", *(name for name, _ in columns), "truth"]
        fig = new_figure(1.7 * len(titles), 1.7 * len(grid) + 0.4)
        axes = fig.subplots(len(grid), len(titles), squeeze=False)
        for r, (label, base, shown) in enumerate(grid):
            panels = [base["image"][0], *(None if e is None else e["pipeline_mask"][0] for e in shown.values()),
                      base["truth"][0]]
            for c, img in enumerate(panels):
                ax = axes[r, c]
                ax.set_xticks([])
                ax.set_yticks([])
                if img is None:  # no job of that pipeline in this cell
                    ax.set_facecolor("0.9")
                elif img.ndim == 3:
                    ax.imshow(img)
                else:
                    ax.imshow(img, cmap="gray_r", vmin=0, vmax=1)
                if r == 0:
                    ax.set_title(titles[c], fontsize=8)
            axes[r, 0].set_ylabel(label, fontsize=8)
        fig.suptitle(f"Masks on the {bg} background", fontsize=10)
        figures[f"masks_{bg}"] = fig
    return figures


__all__ = ["baseline_bars", "denoise_bars", "mask_grids", "morphology_bars", "protocol_curves"]

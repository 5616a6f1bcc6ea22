"""The paper's figures from a gathered sweep (matplotlib on an Agg canvas; pyplot's global state untouched).

Each function returns ``matplotlib.figure.Figure`` objects (or nothing when the sweep has no data for
them), so callers can save them, embed them, or read their lines back.
"""

from __future__ import annotations

import io

import numpy as np
import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from selfmodel.report.intervals import cell_mean
from selfmodel.report.tables import PIPELINE_ORDER, SOME_JOBS_AXES, ok_rows, sort_axes

LEVEL_LABEL = {
    "blur": "Gaussian blur σ (pixels)",
    "sp": "salt-and-pepper p",
    "gauss": "Gaussian noise σ (0–255)",
    "none": "level",
}
TITLE = {"blur": "Gaussian blur", "sp": "Salt-and-pepper noise", "gauss": "Gaussian noise", "none": "Clean"}


def new_figure(width: float, height: float) -> Figure:
    fig = Figure(figsize=(width, height), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def figure_png(fig: Figure) -> bytes:
    """The figure as PNG bytes."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def _pipelines(rows: pd.DataFrame) -> list[str]:
    names = rows["pipeline"].dropna().unique().tolist()
    return sorted(names, key=lambda p: (PIPELINE_ORDER.index(p) if p in PIPELINE_ORDER else 99, str(p)))


def _baseline(panel: pd.DataFrame, key: str) -> tuple[float, str] | None:
    """The reference value of a baseline: its mean over the clean jobs, else over the panel's jobs."""
    if key not in panel or panel[key].isna().all():
        return None
    clean = panel[(panel["noise"] == "none") & panel[key].notna()]
    if len(clean):
        return float(clean[key].mean()), "clean"
    return float(panel[key].mean()), "mean over jobs"


def _lines(label: str, rows: pd.DataFrame, splits: tuple[str, ...]) -> list[tuple[str, pd.DataFrame]]:
    """``rows`` as one line per value of the ``splits`` columns that vary among them, and of ``camera``
    (a scene's camera_jitter) where two scene settings share a panel: never averaged into one point."""
    columns = [*splits, *(c for c in SOME_JOBS_AXES if c in rows and rows[c].dropna().nunique() > 1)]
    if not columns:
        return [(label, rows)]
    keys = rows[columns].astype(object).where(rows[columns].notna(), "")
    groups = keys.apply(tuple, axis=1)
    out = []
    for key in sorted(groups.unique()):
        named = ", ".join(f"{c}={v}" if c in SOME_JOBS_AXES else str(v)
                          for c, v in zip(columns, key, strict=True) if v != "")
        out.append((f"{label} ({named})" if named else label, rows[groups == key]))
    return out


def mask_mse_figures(df: pd.DataFrame) -> dict[str, Figure]:
    """For each corruption type: test mask MSE against its level, one line per pipeline starting at the clean
    level 0 (noise=none), one panel per background, with the nearest-neighbour and random-mask baselines as
    horizontal lines. Keys ``mask_mse_<corruption>``. Points are the mean over the seeds of the jobs that share
    them, error bars their 95 % interval (:mod:`selfmodel.report.intervals`); variants and scene cameras are
    lines of their own."""
    rows = ok_rows(df, needs="test/mask_mse")
    per_pose = df.attrs.get("per_pose", {})
    if rows.empty:
        return {}
    kinds = [k for k in ("blur", "sp", "gauss") if (rows["noise"] == k).any()]
    kinds += sorted(k for k in rows["noise"].dropna().unique() if k not in (*kinds, "none", "random"))
    if not kinds and (rows["noise"] == "none").any():
        kinds = ["none"]
    variants = "variant" in rows and rows["variant"].nunique() > 1
    splits = ("variant",) if variants else ()
    figures = {}
    for kind in kinds:
        backgrounds = sorted(rows.loc[rows["noise"].isin([kind, "none"]), "background"].dropna().unique())
        fig = new_figure(4.6 * len(backgrounds) + 0.6, 3.6)
        axes = np.atleast_1d(fig.subplots(1, len(backgrounds), squeeze=False)[0])
        for ax, background in zip(axes, backgrounds, strict=True):
            panel = rows[(rows["background"] == background) & rows["noise"].isin([kind, "none"])]
            for pipeline in _pipelines(panel):
                for label, line in _lines(pipeline, panel[panel["pipeline"] == pipeline], splits):
                    levels = sorted(line["level"].dropna().unique())
                    ivs = [cell_mean(line[line["level"] == v], "mask_mse", per_pose) for v in levels]
                    est = np.array([iv.estimate for iv in ivs])
                    err = np.array([[iv.estimate - iv.lo, iv.hi - iv.estimate] for iv in ivs]).T
                    ax.errorbar(np.array(levels, float), est, yerr=None if np.isnan(err).all() else np.nan_to_num(err),
                                marker="o", capsize=3, label=label)
            for key, name, style in (("test/nn_mask_mse", "NN", "--"),
                                     ("test/random_mask_mse", "random", ":")):
                ref = _baseline(panel, key)
                if ref is not None:
                    ax.axhline(ref[0], color="0.4", linestyle=style, linewidth=1.2,
                               label=f"{name} baseline ({ref[1]})")
            ax.set_title(f"{TITLE.get(kind, kind)}, {background} background")
            ax.set_xlabel(LEVEL_LABEL.get(kind, f"{kind} level"))
            ax.set_ylabel("test mask MSE")
            ax.set_ylim(0, ax.get_ylim()[1] * 1.08)  # room above the random-mask line
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
        figures[f"mask_mse_{kind}"] = fig
    return figures


def _grouped_bars(ax, labels: list[str], series: dict[str, list[float]],
                  errors: dict[str, np.ndarray] | None = None) -> None:
    x = np.arange(len(labels))
    width = 0.8 / max(len(series), 1)
    for i, (name, values) in enumerate(series.items()):
        err = None if errors is None else errors.get(name)
        bars = ax.bar(x + (i - (len(series) - 1) / 2) * width, values, width, yerr=err, capsize=2, label=name)
        ax.bar_label(bars, fmt="%.3g", fontsize=7)
    ax.set_xticks(x, labels, rotation=20, ha="right", fontsize=8)
    ax.grid(alpha=0.3, axis="y")


def segmentation_figure(seg: pd.DataFrame) -> Figure | None:
    """Table I as bars: colour threshold against the learned segmenter, IoU and F1 per background x corruption
    (``seg`` from :func:`selfmodel.report.tables.segmentation_table`)."""
    if seg.empty:
        return None
    means = seg.groupby(["background", "corruption"], sort=True).mean(numeric_only=True).reset_index()
    labels = [f"{b} / {c}" for b, c in zip(means["background"], means["corruption"], strict=True)]
    fig = new_figure(2 * max(4.0, 1.2 * len(labels) + 1.5), 4.0)
    axes = fig.subplots(1, 2)
    for ax, metric in zip(axes, ("iou", "f1"), strict=True):
        series = {name: means[col].tolist() for name, col in (("colour threshold", f"color_{metric}"),
                                                               ("learned", f"learned_{metric}"))}
        _grouped_bars(ax, labels, series)
        ax.set_ylim(0, 1.05)
        ax.set_ylabel("IoU" if metric == "iou" else "F1")
        ax.set_title(f"Segmentation {ax.get_ylabel()}, background / corruption", fontsize=10)
        ax.legend(fontsize=8)
    return fig


def task_figure(tasks: pd.DataFrame) -> Figure | None:
    """One panel per downstream-task metric (trajectory error, damage numbers), bars per pipeline grouped by
    condition, with their intervals over seeds (``tasks`` from :func:`selfmodel.report.tables.task_table`)."""
    axes_cols = {"model", "data", "variant", "experiment", "camera", "pipeline", "background", "noise", "level",
                 "n"}
    # bookkeeping the table shows but a bar chart need not (the same for every pipeline, or not a number)
    bookkeeping = ("_n_waypoints", "_floor_m", "_floor_max_m", "_valid_frac", "_threshold", "_variant")
    metrics = [c for c in tasks.columns if c not in axes_cols and not c.endswith(("_std", "_lo", "_hi"))
               and not c.endswith(bookkeeping) and pd.api.types.is_numeric_dtype(tasks[c])]
    if tasks.empty or not metrics:
        return None
    tasks = sort_axes(tasks)
    level = tasks["level"].map(lambda v: "" if pd.isna(v) or v == 0 else f" {v:g}")
    cond = tasks["background"].astype(str)
    for col in SOME_JOBS_AXES:  # a scene's camera, where the table keeps two apart
        if col in tasks:
            cond = cond + tasks[col].map(lambda v, c=col: "" if pd.isna(v) else f" ({c}={v})")
    tasks = tasks.assign(_cond=cond + " " + tasks["noise"].astype(str) + level)
    conditions = list(dict.fromkeys(tasks["_cond"]))
    fig = new_figure(max(5.0, 1.0 * len(conditions) + 2.5) * min(len(metrics), 3) / 1.5,
                     3.4 * ((len(metrics) + 2) // 3))
    axes = np.atleast_1d(fig.subplots((len(metrics) + 2) // 3, min(len(metrics), 3), squeeze=False).ravel())
    for ax, metric in zip(axes, metrics, strict=False):
        series, errors = {}, {}
        for pipeline in _pipelines(tasks):
            sub = tasks[tasks["pipeline"] == pipeline].groupby("_cond")
            means = sub[metric].mean()
            series[pipeline] = [float(means.get(c, np.nan)) for c in conditions]
            if f"{metric}_lo" in tasks and tasks[f"{metric}_lo"].notna().any():  # over seeds (none with one)
                lo, hi = sub[f"{metric}_lo"].mean(), sub[f"{metric}_hi"].mean()
                down = [series[pipeline][i] - float(lo.get(c, np.nan)) for i, c in enumerate(conditions)]
                up = [float(hi.get(c, np.nan)) - series[pipeline][i] for i, c in enumerate(conditions)]
                errors[pipeline] = np.nan_to_num(np.array([down, up]), nan=0.0).clip(min=0)
        _grouped_bars(ax, conditions, series, errors)
        ax.set_title(metric)
        ax.legend(fontsize=8)
    for ax in axes[len(metrics):]:
        ax.set_visible(False)
    return fig

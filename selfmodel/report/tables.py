"""The report's tables, computed from a gathered sweep (:func:`selfmodel.report.gather.gather`).

Every table averages the ``ok`` jobs that share their keys (seeds are repeats, ``n`` counts them) and shows
only the metrics the sweep has: a column no job wrote is left out, a job that lacks a metric is left out of
its mean.
"""

from __future__ import annotations

import re

import pandas as pd

from selfmodel.report.intervals import with_intervals, with_seed_intervals

PIPELINE_ORDER = ("ffksm", "ffksm_denoised", "ours", "ours_nlm", "ours_no_denoise")
NOISE_ORDER = ("none", "blur", "sp", "gauss", "random")
# Axes that are shown only when they vary across the jobs of a table (seeds are always averaged). ``camera``
# (a scene's camera_jitter) is None for other backgrounds: it varies only when two scene jobs differ.
EXTRA_AXES = ("model", "data", "variant", "experiment", "camera")
SOME_JOBS_AXES = ("camera",)

MAIN_METRICS: dict[str, str] = {
    "test/mask_mse": "mask_mse",
    "test/nn_mask_mse": "nn_mse",
    "test/random_mask_mse": "random_mse",
    "test/mask_mse_ratio_nn": "ratio_nn",
    # the second protocol: against the masks the job's pipeline makes from the corrupted test images
    "test/mask_mse_vs_pipeline": "mask_mse_pipeline",
    "test/nn_mask_mse_vs_pipeline": "nn_mse_pipeline",
    "test/random_mask_mse_vs_pipeline": "random_mse_pipeline",
    "test/iou": "iou",
    "test/f1": "f1",
    "test/train_mask_iou": "train_mask_iou",
    "test/test_mask_iou": "test_mask_iou",
    "test/visible_mask_mse": "visible_mask_mse",  # scenes: against the links' visible pixels
    "test/chamfer_l2": "chamfer_l2",
    "test/point_mse": "point_mse",
    "test/voxel_iou": "voxel_iou",
    "test/ee_error_m": "ee_error_m",
    "test/n_poses": "poses",
    "test/n_3d_poses": "poses_3d",
}
DENOISE_METRICS = ("psnr_noisy", "psnr", "ssim_noisy", "ssim", "boundary_f1_noisy", "boundary_f1",
                   "iou_noisy", "iou", "f1_noisy", "f1", "detect_accuracy", "images_per_s")
SEG_KEY = re.compile(
    r"^test/(?P<background>[^/]+)/(?P<corruption>[^/]+)/(?P<color>color_)?(?P<metric>iou|f1)$"
)


def ok_rows(df: pd.DataFrame, model: str | None = None, needs: str | None = None) -> pd.DataFrame:
    """The jobs that finished (of one model kind, with a value for ``needs``, when given)."""
    rows = df[df["status"] == "ok"]
    if model is not None and "model" in rows:
        rows = rows[rows["model"] == model]
    if needs is not None:
        rows = rows[rows[needs].notna()] if needs in rows else rows.iloc[0:0]
    return rows


def _rank(values: pd.Series, order: tuple[str, ...]) -> pd.Series:
    known = {name: i for i, name in enumerate(order)}
    return values.map(lambda v: (known.get(v, len(order)), str(v)))


def sort_axes(table: pd.DataFrame) -> pd.DataFrame:
    """Rows by pipeline in the paper's order (ffksm, ffksm_denoised, ours, then the rest), background, a
    scene's camera, corruption (none, blur, sp, gauss, ...) and level."""
    keys, ranks = [], {}
    for col, order in (("pipeline", PIPELINE_ORDER), ("background", ()), ("camera", ()), ("noise", NOISE_ORDER)):
        if col in table:
            ranks[f"_{col}"] = _rank(table[col], order)
            keys.append(f"_{col}")
    if "level" in table:
        keys.append("level")
    if not keys:
        return table.reset_index(drop=True)
    out = table.assign(**ranks).sort_values(keys, na_position="last", kind="stable")
    return out.drop(columns=list(ranks)).reset_index(drop=True)


def _varying(rows: pd.DataFrame, axes: tuple[str, ...]) -> list[str]:
    return [a for a in axes if a in rows and rows[a].nunique(dropna=a in SOME_JOBS_AXES) > 1]


def aggregate(rows: pd.DataFrame, keys: list[str], metrics: dict[str, str]) -> pd.DataFrame:
    """Mean of each present metric per group of ``keys`` (renamed by ``metrics``), ``n`` jobs per group, and
    ``<first metric>_std`` across jobs when any group has more than one."""
    present = {k: v for k, v in metrics.items() if k in rows and rows[k].notna().any()}
    if rows.empty or not present:
        return pd.DataFrame(columns=[*keys, "n", *present.values()])
    values = rows[keys + list(present)].copy()
    for col in present:
        values[col] = pd.to_numeric(values[col], errors="coerce")
    grouped = values.groupby(keys, dropna=False, sort=False)
    table = grouped[list(present)].mean().rename(columns=present)
    table.insert(0, "n", grouped.size())
    first_key, first_name = next(iter(present.items()))
    if (table["n"] > 1).any():
        table.insert(2, f"{first_name}_std", grouped[first_key].std())
    return sort_axes(table.reset_index())


def main_table(df: pd.DataFrame) -> pd.DataFrame:
    """The self-model's results: one row per pipeline x background x corruption x level (x any other varying
    axis), each value the mean over the cell's seeds with its 95 % interval (``_lo``, ``_hi``:
    :mod:`selfmodel.report.intervals`), ``seeds`` the seeds it has, and the ratios with theirs: ``vs_clean`` =
    mask MSE / the same pipeline's clean-image mask MSE (noise=none, same background), ``ratio_nn`` = mask MSE /
    the nearest-neighbour baseline's, the same under the second protocol (``_pipeline``: against the masks the
    pipeline makes from the corrupted test images), and, when the jobs scored 3-D morphology,
    ``chamfer_vs_clean`` and ``point_mse_vs_clean`` for the predicted body's Chamfer-L2 and point MSE."""
    rows = ok_rows(df, needs="test/mask_mse")
    extra = _varying(rows, EXTRA_AXES)
    keys = [*extra, "pipeline", "background", "noise", "level"]
    table = aggregate(rows, keys, MAIN_METRICS)
    if table.empty:
        return table
    return with_intervals(table, rows, keys, [*extra, "pipeline", "background"], df.attrs.get("per_pose", {}))


def interval_text(estimate: float, lo: float, hi: float) -> str:
    """``"0.00674 [0.0061, 0.0072]"`` (4 significant digits; no brackets without an interval, '–' without a value).

    Example:
        >>> interval_text(1.125, 1.05, 1.2), interval_text(0.5, float("nan"), float("nan"))
        ('1.125 [1.05, 1.2]', '0.5')
    """
    if pd.isna(estimate):
        return "–"
    if pd.isna(lo) or pd.isna(hi):
        return f"{estimate:.4g}"
    return f"{estimate:.4g} [{lo:.4g}, {hi:.4g}]"


def by_pipeline(main: pd.DataFrame, value: str, interval: bool = False) -> pd.DataFrame:
    """One column per pipeline: ``value`` of the main table per background x corruption x level (x any
    other varying axis), for comparing pipelines side by side; ``interval``: each cell as text with its 95 %
    interval (:func:`interval_text`)."""
    if main.empty or value not in main:
        return pd.DataFrame()
    index = [c for c in main.columns if c in (*EXTRA_AXES, "background", "noise", "level")]
    if interval and f"{value}_lo" in main:
        text = [interval_text(*v) for v in main[[value, f"{value}_lo", f"{value}_hi"]].itertuples(index=False)]
        table = main.assign(_text=text).pivot_table(index=index, columns="pipeline", values="_text",
                                                     aggfunc="first", dropna=False)
        table = table.dropna(how="all").reset_index()
        table.columns.name = None
        pipelines = [c for c in table.columns if c not in index]
        ordered = sorted(pipelines, key=lambda p: (PIPELINE_ORDER.index(p) if p in PIPELINE_ORDER else 99, p))
        return sort_axes(table[[*index, *ordered]].fillna("–"))
    table = main.pivot_table(index=index, columns="pipeline", values=value, aggfunc="mean", dropna=False)
    table = table.dropna(how="all").reset_index()
    table.columns.name = None
    pipelines = [c for c in table.columns if c not in index]
    ordered = sorted(pipelines, key=lambda p: (PIPELINE_ORDER.index(p) if p in PIPELINE_ORDER else 99, p))
    return sort_axes(table[[*index, *ordered]])


def segmentation_table(df: pd.DataFrame) -> pd.DataFrame:
    """Table I: colour threshold against the learned segmenter, IoU and F1, per background and corruption.

    From ``model=segmenter`` jobs: their configured test split (``test/iou``, ``test/color_iou``, ...)
    and every held-out grid condition (``test/<background>/<corruption>/[color_]iou|f1``).
    """
    records = []
    for _, row in ok_rows(df, model="segmenter").iterrows():
        conditions: dict[tuple[str, str], dict[str, float]] = {}
        level = row.get("level")
        own = str(row.get("noise")) + ("" if pd.isna(level) or level == 0 else f" {level:g}")
        for key, name in (("test/iou", "iou"), ("test/f1", "f1"), ("test/color_iou", "color_iou"),
                          ("test/color_f1", "color_f1")):
            if key in row and pd.notna(row[key]):
                conditions.setdefault((f"{row.get('background')} (trained)", own), {})[name] = row[key]
        for key, value in row.items():
            match = SEG_KEY.match(str(key))
            if match and pd.notna(value):
                name = ("color_" if match["color"] else "") + match["metric"]
                conditions.setdefault((match["background"], match["corruption"]), {})[name] = value
        for (background, corruption), values in conditions.items():
            records.append({"job": row["job"], "background": background, "corruption": corruption, **values})
    cols = ["job", "background", "corruption", "color_iou", "color_f1", "iou", "f1"]
    table = pd.DataFrame(records, columns=cols)
    return table.rename(columns={"iou": "learned_iou", "f1": "learned_f1"})


def pipeline_mask_table(df: pd.DataFrame, main: pd.DataFrame | None = None) -> pd.DataFrame:
    """IoU of the masks each pipeline fed the self-model (``test/train_mask_iou``) per background x
    corruption, one column per pipeline (``main``: the main table of ``df``, when already made)."""
    return by_pipeline(main_table(df) if main is None else main, "train_mask_iou")


def denoise_table(df: pd.DataFrame) -> pd.DataFrame:
    """``model=denoise`` jobs: each filter's PSNR / SSIM / boundary F1 / colour-threshold IoU before
    (``_noisy``) and after, per corruption and level."""
    rows = ok_rows(df, model="denoise")
    keys = [*_varying(rows, EXTRA_AXES), "background", "noise", "level", "denoise"]
    return aggregate(rows, keys, {f"test/{m}": m for m in DENOISE_METRICS})


def task_table(df: pd.DataFrame) -> pd.DataFrame:
    """Downstream tasks (every ``task/...`` metric: trajectory, damage) per pipeline and condition: the mean
    over seeds, each with its 95 % interval over seeds (``_lo``, ``_hi``; none with one seed)."""
    task_cols = sorted(c for c in df.columns if str(c).startswith("task/"))
    rows = ok_rows(df)
    if task_cols:
        rows = rows[rows[task_cols].notna().any(axis=1)]
    keys = [*_varying(rows, EXTRA_AXES), "pipeline", "background", "noise", "level"]
    names = {c: c.removeprefix("task/") for c in task_cols}
    table = aggregate(rows, keys, names)
    if table.empty:
        return table
    return with_seed_intervals(table.drop(columns=[c for c in table if c.endswith("_std")]), rows, keys, names)


def status_counts(df: pd.DataFrame) -> dict[str, int]:
    """Jobs per status: ``{"ok": .., "failed": .., "missing": ..}``."""
    counts = df["status"].value_counts()
    return {s: int(counts.get(s, 0)) for s in ("ok", "failed", "missing")}

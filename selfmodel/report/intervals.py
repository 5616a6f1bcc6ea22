"""The intervals of the report's self-model cells: each cell's jobs as per-seed samples of per-pose errors, and the
bootstrap of :mod:`selfmodel.report.stats` over them, for means and for ratios (to the clean cell, to the nearest
neighbour, between pipelines).

A cell is the jobs of one row of the main table (one pipeline x background x corruption x level, seeds apart). A
job's per-pose values come from its ``test_per_pose.csv`` (``df.attrs["per_pose"]``, :mod:`selfmodel.report.gather`);
a job without that file counts as one value, its mean from ``metrics.json``, so its cell's interval is over seeds
alone.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
import pandas as pd

from selfmodel.report.stats import Interval, mean_interval, ratio_interval

#: main-table column -> (the metrics.json key of its mean, the per-pose column behind it)
SAMPLED: dict[str, tuple[str, str]] = {
    "mask_mse": ("test/mask_mse", "mask_mse"),
    "nn_mse": ("test/nn_mask_mse", "nn_mask_mse"),
    "random_mse": ("test/random_mask_mse", "random_mask_mse"),
    "mask_mse_pipeline": ("test/mask_mse_vs_pipeline", "mask_mse_vs_pipeline"),
    "nn_mse_pipeline": ("test/nn_mask_mse_vs_pipeline", "nn_mask_mse_vs_pipeline"),
    "random_mse_pipeline": ("test/random_mask_mse_vs_pipeline", "random_mask_mse_vs_pipeline"),
    "visible_mask_mse": ("test/visible_mask_mse", "visible_mask_mse"),
    "chamfer_l2": ("test/chamfer_l2", "chamfer_l2"),
    "point_mse": ("test/point_mse", "point_mse"),
    "voxel_iou": ("test/voxel_iou", "voxel_iou"),
    "ee_error_m": ("test/ee_error_m", "ee_error_m"),
}
#: ratio column -> (numerator column, denominator column, "cell": the same jobs | "clean": the same pipeline's
#: clean-image cell on the same background)
RATIOS: dict[str, tuple[str, str, str]] = {
    "vs_clean": ("mask_mse", "mask_mse", "clean"),
    "ratio_nn": ("mask_mse", "nn_mse", "cell"),
    "vs_clean_pipeline": ("mask_mse_pipeline", "mask_mse_pipeline", "clean"),
    "ratio_nn_pipeline": ("mask_mse_pipeline", "nn_mse_pipeline", "cell"),
    "chamfer_vs_clean": ("chamfer_l2", "chamfer_l2", "clean"),
    "point_mse_vs_clean": ("point_mse", "point_mse", "clean"),
}


def seed_samples(rows: pd.DataFrame, column: str, per_pose: Mapping[str, Mapping[str, np.ndarray]]) -> dict:
    """{seed: values} of ``column`` (a key of :data:`SAMPLED`) over the jobs ``rows``: each job's finite per-pose
    values in pose order, else its mean; jobs of one seed joined; seeds in sorted order."""
    key, pose_column = SAMPLED[column]
    out: dict = {}
    for _, row in rows.iterrows():
        values = None
        arrays = per_pose.get(row["job"])
        if arrays is not None and pose_column in arrays:
            v = np.asarray(arrays[pose_column], dtype=float)
            values = v[np.isfinite(v)] if np.isfinite(v).any() else None
        if values is None and key in row and pd.notna(row[key]) and math.isfinite(float(row[key])):
            values = np.array([float(row[key])])
        if values is not None:
            out.setdefault(row.get("seed"), []).append(values)
    return {s: np.concatenate(out[s]) for s in sorted(out, key=str)}


def cell_mean(rows: pd.DataFrame, column: str, per_pose: Mapping) -> Interval:
    """The mean of ``column`` over a cell's jobs with its 95 % interval (NaN when no job has it)."""
    samples = seed_samples(rows, column, per_pose)
    if not samples:
        return Interval(math.nan, math.nan, math.nan)
    return mean_interval(list(samples.values()))


def cell_ratio(num_rows: pd.DataFrame, num_column: str, den_rows: pd.DataFrame, den_column: str,
               per_pose: Mapping) -> Interval:
    """The ratio of two cells' means (e.g. a corrupted cell over its clean one) with its 95 % interval, paired
    pose by pose when both cells have the same seeds with the same poses each
    (:func:`selfmodel.report.stats.paired`)."""
    num, den = seed_samples(num_rows, num_column, per_pose), seed_samples(den_rows, den_column, per_pose)
    if not num or not den:
        return Interval(math.nan, math.nan, math.nan)
    # paired only when both cells hold the same seeds (same data stream, same test poses in each)
    return ratio_interval(list(num.values()), list(den.values()), pair=list(num) == list(den))


def n_seeds(rows: pd.DataFrame) -> int:
    """How many seeds a cell's jobs hold."""
    return int(rows["seed"].nunique(dropna=False)) if "seed" in rows else len(rows)


def _matching(rows: pd.DataFrame, keys: list[str], values: Mapping) -> pd.DataFrame:
    mask = pd.Series(True, index=rows.index)
    for key in keys:
        v = values[key]
        mask &= rows[key].isna() if pd.isna(v) else rows[key] == v
    return rows[mask]


def with_intervals(table: pd.DataFrame, rows: pd.DataFrame, keys: list[str], same: list[str],
                   per_pose: Mapping) -> pd.DataFrame:
    """The main table (``table``, one row per ``keys`` group of the jobs ``rows``) with ``seeds``, every sampled
    column's ``_lo`` / ``_hi``, and every ratio of :data:`RATIOS` with its ``_lo`` / ``_hi``; a ratio to the
    clean cell takes the jobs that share ``same`` (the other axes, the pipeline, the background) with
    ``noise == "none"``."""
    table = table.copy()
    means: dict[str, list[Interval]] = {c: [] for c in SAMPLED if c in table}
    ratios: dict[str, list[Interval]] = {r: [] for r, (num, den, _) in RATIOS.items() if num in table and den in table}
    seeds = []
    for _, trow in table.iterrows():
        cell = _matching(rows, keys, trow)
        seeds.append(n_seeds(cell))
        for column in means:
            means[column].append(cell_mean(cell, column, per_pose))
        clean = _matching(rows[rows["noise"] == "none"], same, trow)
        for name in ratios:
            num, den, where = RATIOS[name]
            ref = cell if where == "cell" else clean
            ratios[name].append(cell_ratio(cell, num, ref, den, per_pose))
    table["seeds"] = seeds
    for column, ivs in means.items():
        table[f"{column}_lo"] = [iv.lo for iv in ivs]
        table[f"{column}_hi"] = [iv.hi for iv in ivs]
    for name, ivs in ratios.items():  # the ratio of the means (not a mean of the jobs' own ratios)
        table[name] = [iv.estimate for iv in ivs]
        table[f"{name}_lo"] = [iv.lo for iv in ivs]
        table[f"{name}_hi"] = [iv.hi for iv in ivs]
    return ordered(table, keys)


def with_seed_intervals(table: pd.DataFrame, rows: pd.DataFrame, keys: list[str],
                        columns: Mapping[str, str]) -> pd.DataFrame:
    """``table`` (one row per ``keys`` group of the jobs ``rows``) with ``<name>_lo`` / ``<name>_hi`` after each
    ``name`` of ``columns`` ({metrics key: table column}): the 95 % interval over the group's seeds of the jobs'
    own values (one value per job, e.g. a downstream task's result; NaN with one seed)."""
    table = table.copy()
    for key, name in columns.items():
        if name not in table or key not in rows:
            continue
        ivs = []
        for _, trow in table.iterrows():
            cell = _matching(rows, keys, trow)
            values = pd.to_numeric(cell[key], errors="coerce")
            by_seed = [np.array([v]) for v in values.groupby(cell["seed"].astype(str)).mean() if math.isfinite(v)]
            ivs.append(mean_interval(by_seed) if by_seed else Interval(math.nan, math.nan, math.nan))
        at = table.columns.get_loc(name) + 1
        table.insert(at, f"{name}_lo", [iv.lo for iv in ivs])
        table.insert(at + 1, f"{name}_hi", [iv.hi for iv in ivs])
    return table


#: the main table's columns after its keys, in this order (each with its _lo / _hi where it has them)
ORDER: tuple[str, ...] = (
    "n", "seeds", "poses", "mask_mse", "mask_mse_std", "vs_clean", "nn_mse", "random_mse", "ratio_nn",
    "mask_mse_pipeline", "vs_clean_pipeline", "nn_mse_pipeline", "random_mse_pipeline", "ratio_nn_pipeline",
    "iou", "f1", "train_mask_iou", "test_mask_iou", "visible_mask_mse", "poses_3d", "chamfer_l2",
    "chamfer_vs_clean", "point_mse", "point_mse_vs_clean", "voxel_iou", "ee_error_m",
)


def ordered(table: pd.DataFrame, keys: list[str]) -> pd.DataFrame:
    """``table``'s columns: ``keys``, then :data:`ORDER` (each followed by its ``_lo``, ``_hi``), then the rest."""
    columns = [c for c in keys if c in table]
    for name in ORDER:
        columns += [c for c in (name, f"{name}_lo", f"{name}_hi") if c in table and c not in columns]
    columns += [c for c in table.columns if c not in columns]
    return table[columns]


__all__ = ["ORDER", "RATIOS", "SAMPLED", "cell_mean", "cell_ratio", "n_seeds", "ordered", "seed_samples",
           "with_intervals",
           "with_seed_intervals"]

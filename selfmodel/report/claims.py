"""The paper's claims, each settled per cell by a 95 % interval: ``holds`` (the whole interval inside the claimed
range), ``fails`` (the whole interval outside), ``tie`` (it straddles a bound: not settled at 95 %), ``no
interval`` (one number in all).

A claim is a ratio and the range the paper says it lies in: a corrupted cell over the same pipeline's clean cell
("noise alone raises FFKSM's error 3-5x", under each scoring protocol and in 3-D), one pipeline over another in
the same cell ("ours beats FFKSM"), or the self-model over its nearest-neighbour baseline. The ratios to the clean
cell and to the baseline are the main table's (:mod:`selfmodel.report.intervals`); a ratio between pipelines is
paired pose by pose within each seed (the jobs of one seed score the same test poses).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import pandas as pd

from selfmodel.report.intervals import cell_ratio, n_seeds
from selfmodel.report.stats import Interval, mark


@dataclass(frozen=True)
class Claim:
    """``text``: what is claimed; ``ratio``: a main-table ratio column (``vs_clean``, ...) or ``"a/b"`` for one
    pipeline's ``metric`` over another's in the same cell; ``pipeline``: whose cells (for a main-table ratio);
    ``low``, ``high``: the claimed range; ``corrupted``: only cells with a corruption; ``protocol``: how the
    cells were scored (``clean truth``, ``pipeline masks``, ``3-D``)."""

    name: str
    text: str
    ratio: str
    low: float = -math.inf
    high: float = math.inf
    pipeline: str | None = None
    metric: str = "mask_mse"
    corrupted: bool = True
    protocol: str = "clean truth"


CLAIMS: tuple[Claim, ...] = (
    Claim("noise_raises_ffksm", "noise alone raises FFKSM's mask MSE 3-5x over clean", "vs_clean", 3.0, 5.0,
          pipeline="ffksm"),
    Claim("noise_raises_ffksm_pipeline", "noise alone raises FFKSM's mask MSE 3-5x over clean",
          "vs_clean_pipeline", 3.0, 5.0, pipeline="ffksm", protocol="pipeline masks"),
    Claim("noise_raises_ffksm_3d", "noise alone raises FFKSM's 3-D (Chamfer-L2) error 3-5x over clean",
          "chamfer_vs_clean", 3.0, 5.0, pipeline="ffksm", protocol="3-D"),
    Claim("ours_within_1.2", "ours stays within 1.2x of its clean-image mask MSE", "vs_clean", high=1.2,
          pipeline="ours"),
    Claim("ours_within_1.2_3d", "ours stays within 1.2x of its clean-image 3-D error", "chamfer_vs_clean",
          high=1.2, pipeline="ours", protocol="3-D"),
    Claim("ours_beats_ffksm", "ours has a lower mask MSE than FFKSM", "ours/ffksm", high=1.0, corrupted=False),
    Claim("ours_beats_ffksm_denoised", "ours has a lower mask MSE than FFKSM with the matched filter",
          "ours/ffksm_denoised", high=1.0, corrupted=False),
    Claim("denoising_helps_ffksm", "denoising lowers FFKSM's mask MSE", "ffksm_denoised/ffksm", high=1.0),
    Claim("ours_filters_help", "ours' filters lower its mask MSE", "ours/ours_no_denoise", high=1.0),
    Claim("ours_beats_nn", "ours beats the nearest-neighbour baseline", "ratio_nn", high=1.0, pipeline="ours",
          corrupted=False),
    Claim("ffksm_beats_nn", "FFKSM beats the nearest-neighbour baseline", "ratio_nn", high=1.0,
          pipeline="ffksm", corrupted=False),
)

COLUMNS = ("claim", "text", "protocol", "ratio", "background", "noise", "level", "seeds", "estimate", "lo",
           "hi", "range", "mark")


def _range(low: float, high: float) -> str:
    if math.isinf(low):
        return f"<= {high:g}"
    if math.isinf(high):
        return f">= {low:g}"
    return f"{low:g}-{high:g}"


def _cell_rows(rows: pd.DataFrame, axes: dict, pipeline: str) -> pd.DataFrame:
    mask = rows["pipeline"] == pipeline
    for key, value in axes.items():
        mask &= rows[key].isna() if pd.isna(value) else rows[key] == value
    return rows[mask]


def claims_table(main: pd.DataFrame, rows: pd.DataFrame, per_pose: dict) -> pd.DataFrame:
    """Every claim of :data:`CLAIMS` in every cell the sweep has for it: its ratio, interval and mark.

    ``main`` is the main table (:func:`selfmodel.report.tables.main_table`), ``rows`` the jobs it was made from
    (their per-pose values in ``per_pose``, as ``df.attrs["per_pose"]``)."""
    records = []
    if main.empty:
        return pd.DataFrame(columns=COLUMNS)
    extra = [c for c in main.columns if c in ("model", "data", "variant", "experiment", "camera")]
    cell_keys = [*extra, "background", "noise", "level"]
    for claim in CLAIMS:
        if "/" in claim.ratio:
            top, bottom = claim.ratio.split("/")
            cells = main[main["pipeline"] == top]
        else:
            if claim.ratio not in main:
                continue
            cells = main[main["pipeline"] == claim.pipeline]
        if claim.corrupted:
            cells = cells[cells["noise"] != "none"]
        for _, cell in cells.iterrows():
            axes = {k: cell[k] for k in cell_keys}
            if "/" in claim.ratio:
                num, den = _cell_rows(rows, axes, top), _cell_rows(rows, axes, bottom)
                if den.empty:
                    continue
                iv = cell_ratio(num, claim.metric, den, claim.metric, per_pose)
                seeds = min(n_seeds(num), n_seeds(den))
            else:
                iv = Interval(cell[claim.ratio], cell.get(f"{claim.ratio}_lo", math.nan),
                              cell.get(f"{claim.ratio}_hi", math.nan))
                seeds = int(cell["seeds"])
            if not math.isfinite(iv.estimate):
                continue
            records.append({
                "claim": claim.name, "text": claim.text, "protocol": claim.protocol, "ratio": claim.ratio,
                **{k: cell[k] for k in extra}, "background": cell["background"], "noise": cell["noise"],
                "level": cell["level"], "seeds": seeds, "estimate": iv.estimate, "lo": iv.lo, "hi": iv.hi,
                "range": _range(claim.low, claim.high), "mark": mark(iv, claim.low, claim.high),
            })
    columns = [c for c in COLUMNS[:4]] + extra + list(COLUMNS[4:])
    return pd.DataFrame(records, columns=columns)


def mark_counts(claims: pd.DataFrame) -> pd.DataFrame:
    """Per claim (and protocol): how many cells it holds, fails, ties or has no interval in."""
    if claims.empty:
        return pd.DataFrame(columns=["claim", "text", "protocol", "holds", "fails", "tie", "no interval"])
    counts = claims.pivot_table(index=["claim", "text", "protocol"], columns="mark", values="estimate",
                                aggfunc="size", fill_value=0)
    for name in ("holds", "fails", "tie", "no interval"):
        if name not in counts:
            counts[name] = 0
    order = {c.name: i for i, c in enumerate(CLAIMS)}
    out = counts[["holds", "fails", "tie", "no interval"]].reset_index()
    out.columns.name = None
    return out.sort_values("claim", key=lambda s: s.map(order)).reset_index(drop=True)


CROSSING_RATIOS = (("vs_clean", "clean truth"), ("vs_clean_pipeline", "pipeline masks"), ("chamfer_vs_clean", "3-D"))


def crossings(main: pd.DataFrame, pipeline: str = "ffksm", threshold: float = 3.0) -> pd.DataFrame:
    """Where a pipeline's rise over its clean error reaches ``threshold`` (the paper's 3x), per background,
    corruption type and protocol: the lowest level whose estimate reaches it (``reached_at``), the lowest whose
    whole 95 % interval is above it (``settled_at``), the highest level swept (``up_to``) and the rise there;
    NaN where no level reaches it."""
    columns = ["pipeline", "background", "noise", "protocol", "reached_at", "settled_at", "up_to", "rise_at_top",
               "rise_at_top_lo", "rise_at_top_hi", "seeds"]
    records = []
    if main.empty:
        return pd.DataFrame(columns=columns)
    rows = main[(main["pipeline"] == pipeline) & (main["noise"] != "none")]
    for (background, noise), cell in rows.groupby(["background", "noise"], sort=True):
        cell = cell.sort_values("level")
        for ratio, protocol in CROSSING_RATIOS:
            if ratio not in cell or cell[ratio].isna().all():
                continue
            reached = cell[cell[ratio] >= threshold]
            settled = cell[cell.get(f"{ratio}_lo", pd.Series(math.nan, index=cell.index)) >= threshold]
            top = cell.iloc[-1]
            records.append({
                "pipeline": pipeline, "background": background, "noise": noise, "protocol": protocol,
                "reached_at": reached["level"].min() if len(reached) else math.nan,
                "settled_at": settled["level"].min() if len(settled) else math.nan,
                "up_to": top["level"], "rise_at_top": top[ratio], "rise_at_top_lo": top.get(f"{ratio}_lo", math.nan),
                "rise_at_top_hi": top.get(f"{ratio}_hi", math.nan), "seeds": int(cell["seeds"].min()),
            })
    return pd.DataFrame(records, columns=columns)


__all__ = ["CLAIMS", "Claim", "claims_table", "crossings", "mark_counts"]

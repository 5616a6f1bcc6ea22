"""Write the study report: a self-contained HTML page (figures embedded as base64 PNG, tables as HTML),
the per-job table and the main table as CSV, and every figure as a PNG file; each file written atomically."""

from __future__ import annotations

import base64
import datetime as _dt
import html
import os
from pathlib import Path

import pandas as pd

from selfmodel.base.atomic import atomic_write_bytes, atomic_write_text
from selfmodel.report import figures as F
from selfmodel.report import paper_figures as P
from selfmodel.report import tables as T
from selfmodel.report.study import StudyTables, study_tables

CSS = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1200px; color: #222; }
h1 { font-size: 1.6em; } h2 { border-bottom: 1px solid #ccc; padding-bottom: .2em; margin-top: 2em; }
table.t { border-collapse: collapse; font-size: .85em; margin: .5em 0 1em; }
table.t th, table.t td { padding: .25em .6em; border-bottom: 1px solid #e3e3e3; text-align: right; }
table.t th { background: #f3f3f3; } table.t td:first-child, table.t th:first-child { text-align: left; }
.note { color: #555; font-size: .9em; } img { max-width: 100%; margin: .5em 0; }
.failed { color: #a00; } .missing { color: #a60; } .ok { color: #070; }
"""
# What the main table's columns mean, shown under it.
MAIN_NOTE = (
    "Each value is the mean over the cell's seeds (seeds) of each seed's mean over its test poses; _lo and _hi "
    "bound its 95 % interval (bootstrap over seeds and over test poses within each). "
    "mask_mse: test mask MSE of the self-model against the simulator's clean ground truth; "
    "vs_clean: that MSE divided by the same pipeline's clean-image (noise=none) MSE on the same "
    "background; mask_mse_pipeline, vs_clean_pipeline, nn_mse_pipeline, ratio_nn_pipeline: the same against "
    "the masks the job's own pipeline makes from the corrupted test images (the second protocol); "
    "chamfer_vs_clean, point_mse_vs_clean: the same ratio for the Chamfer-L2 error and the point MSE of the "
    "predicted 3-D body; nn_mse / random_mse: the nearest-training-pose and random-training-mask baselines "
    "(built from the masks the pipeline produced); ratio_nn: mask_mse / nn_mse; train_mask_iou, test_mask_iou: "
    "IoU of the masks the pipeline made of the training images (what the self-model learned from) and of the "
    "test images; n: jobs averaged."
)
CLAIMS_NOTE = (
    "A claim is a ratio and the range the paper puts it in. Per cell: holds (the whole 95 % interval inside "
    "the range), fails (the whole interval outside), tie (the interval straddles a bound: not settled at 95 %), "
    "no interval (one number in all). Ratios between pipelines pair the jobs of each seed pose by pose."
)


def _fmt(value: float) -> str:
    return f"{value:.4g}"


def table_html(table: pd.DataFrame) -> str:
    """A DataFrame as an HTML table (4 significant digits, '–' for missing values)."""
    if table.empty:
        return '<p class="note">(no jobs)</p>'
    return table.to_html(index=False, float_format=_fmt, na_rep="–", border=0, classes="t", escape=True)


def figure_html(name: str, png: bytes) -> str:
    data = base64.b64encode(png).decode("ascii")
    return f'<img alt="{html.escape(name)}" title="{html.escape(name)}" src="data:image/png;base64,{data}">'


def _section(title: str, *parts: str) -> str:
    return f"<h2>{html.escape(title)}</h2>\n" + "\n".join(parts)


def _note(text: str) -> str:
    return f'<p class="note">{html.escape(text)}</p>'


def _status_line(df: pd.DataFrame) -> str:
    counts = T.status_counts(df)
    parts = [f'<span class="{s}">{n} {s}</span>' for s, n in counts.items()]
    return f"<p>{len(df)} jobs: {', '.join(parts)}.</p>"


def build_figures(df: pd.DataFrame, tables: StudyTables | None = None) -> dict[str, bytes]:
    """Every figure the sweep's data allows, as PNG bytes, by name."""
    tables = study_tables(df) if tables is None else tables
    figs = dict(F.mask_mse_figures(df))
    for make in (P.protocol_curves, P.baseline_bars, P.denoise_bars, P.morphology_bars):
        figs.update(make(tables.main))
    figs.update(P.mask_grids(df))
    seg = F.segmentation_figure(tables.segmentation)
    if seg is not None:
        figs["segmentation"] = seg
    tasks = F.task_figure(tables.tasks)
    if tasks is not None:
        figs["tasks"] = tasks
    return {name: F.figure_png(fig) for name, fig in figs.items()}


def _figures(pngs: dict[str, bytes], *prefixes: str) -> list[str]:
    return [figure_html(n, b) for n, b in pngs.items() if n.startswith(prefixes)]


def _seed_line(main: pd.DataFrame) -> str:
    seeds = sorted({int(n) for n in main["seeds"]})
    said = f"{seeds[0]}" if len(seeds) == 1 else f"{seeds[0]}-{seeds[-1]}"
    one = " (one seed: intervals over test poses alone, not over seeds)" if seeds == [1] else ""
    return f"<p>Seeds per cell: <b>{said}</b>{html.escape(one)}; intervals are 95 % (bootstrap over seeds and " \
           "test poses within each).</p>"


def render_html(df: pd.DataFrame, pngs: dict[str, bytes], sweep_dir: str | os.PathLike | None = None,
                tables: StudyTables | None = None) -> str:
    """The report page for the gathered table ``df``, its figures ``pngs`` and its tables (made from ``df``
    when not given)."""
    tables = study_tables(df) if tables is None else tables
    sections = []
    problems = df[df["status"] != "ok"]
    if len(problems):
        cols = [c for c in ("job", "status", "error_type", "error", "overrides") if c in problems]
        sections.append(_section("Jobs without results", table_html(problems[cols])))
    main = tables.main
    if not tables.claims.empty:
        sections.append(_section(
            "Claims at 95 %", _note(CLAIMS_NOTE), table_html(tables.marks),
            "<details><summary>every claim in every cell (also claims.csv)</summary>"
            + table_html(tables.claims) + "</details>",
            *(() if tables.crossings.empty else (
                "<h3>Where FFKSM's rise over its clean error reaches 3x (also crossings.csv)</h3>",
                _note("reached_at: the lowest level whose estimate is 3x or more; settled_at: the lowest whose whole "
                      "interval is; up_to: the highest level swept, rise_at_top the rise there (– where none "
                      "reaches 3x)."),
                table_html(tables.crossings)))))
    if not main.empty:
        side = [f"<h3>{html.escape(title)}</h3>" + table_html(T.by_pipeline(main, value, interval=True))
                for value, title in (("mask_mse", "mask MSE by pipeline"),
                                     ("vs_clean", "mask MSE / clean-image mask MSE by pipeline"),
                                     ("vs_clean_pipeline", "the same against the pipeline's own masks of the "
                                                           "corrupted test images"),
                                     ("ratio_nn", "mask MSE / nearest-neighbour baseline by pipeline"),
                                     ("chamfer_vs_clean", "3-D Chamfer error / clean-image Chamfer error "
                                                          "by pipeline"),
                                     ("point_mse_vs_clean", "3-D point MSE / clean-image point MSE by pipeline"))
                if value in main]
        sections.append(_section("Self-model: mask MSE per pipeline and corruption", _seed_line(main), *side,
                                 *_figures(pngs, "level_", "mask_mse_", "baselines", "denoise_bars",
                                           "morphology_"),
                                 "<h3>all numbers</h3>", table_html(main), _note(MAIN_NOTE)))
    grids = _figures(pngs, "masks_")
    if grids:
        sections.append(_section("Masks: image, colour threshold, learned segmenter, truth", *grids))
    masks = T.pipeline_mask_table(df, main)
    if not masks.empty:
        sections.append(_section("Masks fed to the self-model (IoU against ground truth, per pipeline)",
                                 table_html(masks)))
    seg = tables.segmentation
    if not seg.empty:
        show = seg if seg["job"].nunique() > 1 else seg.drop(columns="job")
        parts = [f"<h3>background: {html.escape(str(bg))}</h3>" + table_html(rows.drop(columns="background"))
                 for bg, rows in show.groupby("background", sort=True)]
        if "segmentation" in pngs:
            parts.append(figure_html("segmentation", pngs["segmentation"]))
        sections.append(_section("Segmentation: colour threshold against the learned segmenter (Table I)",
                                 _note("IoU and F1 of the robot mask against ground truth."), *parts))
    den = tables.denoise
    if not den.empty:
        sections.append(_section(
            "Denoising (model=denoise)",
            _note("_noisy: the corrupted image before the filter; boundary_f1, iou and f1 are of FFKSM's "
                  "colour-threshold mask of the image against ground truth."),
            table_html(den),
        ))
    tasks = tables.tasks
    if not tasks.empty:
        parts = [table_html(tasks), _note("_lo, _hi: the 95 % interval over seeds (none with one seed).")]
        if "tasks" in pngs:
            parts.append(figure_html("tasks", pngs["tasks"]))
        sections.append(_section("Downstream tasks (trajectory following, damage)", *parts))
    sections.append(_section("All jobs", "<details><summary>one row per job (also results.csv)</summary>"
                             + table_html(df) + "</details>"))
    where = f"<p>Sweep: <code>{html.escape(str(sweep_dir))}</code></p>" if sweep_dir is not None else ""
    stamp = _dt.datetime.now().strftime("%Y-%m-%d %H:%M")
    return (
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
        f"<title>Study report</title><style>{CSS}</style></head><body>\n"
        f"<h1>Robust visual self-modeling: study report</h1>\n{where}{_status_line(df)}"
        f'<p class="note">Generated {stamp} by <code>python -m selfmodel.report</code>.</p>\n'
        + "\n".join(sections) + "\n</body></html>\n"
    )


def write_report(
    df: pd.DataFrame, out_dir: str | os.PathLike, sweep_dir: str | os.PathLike | None = None,
    tables: StudyTables | None = None,
) -> Path:
    """Write ``report.html``, ``results.csv`` (one row per job), ``summary.csv`` (the main table, with its
    intervals), ``claims.csv`` (every claim per cell with its mark), ``crossings.csv`` (where FFKSM's rise
    reaches 3x) and ``figures/<name>.png`` into
    ``out_dir``; returns the path of ``report.html``."""
    out = Path(out_dir)
    tables = study_tables(df) if tables is None else tables
    pngs = build_figures(df, tables)
    for old in (out / "figures").glob("*.png"):
        if old.stem not in pngs:  # a figure an earlier report drew from data that is gone
            old.unlink()
    for name, png in pngs.items():
        atomic_write_bytes(out / "figures" / f"{name}.png", png)
    atomic_write_text(out / "results.csv", df.to_csv(index=False))
    atomic_write_text(out / "summary.csv", tables.main.to_csv(index=False))
    atomic_write_text(out / "claims.csv", tables.claims.to_csv(index=False))
    atomic_write_text(out / "crossings.csv", tables.crossings.to_csv(index=False))
    return atomic_write_text(out / "report.html", render_html(df, pngs, sweep_dir, tables))

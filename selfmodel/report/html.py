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
from selfmodel.report import tables as T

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
    "mask_mse: test mask MSE of the self-model against the simulator's clean ground truth; "
    "vs_clean: that MSE divided by the same pipeline's clean-image (noise=none) MSE on the same "
    "background; chamfer_vs_clean: the same ratio for the Chamfer-L2 error of the predicted 3-D body; "
    "nn_mse / random_mse: the nearest-training-pose and random-training-mask baselines "
    "(built from the masks the pipeline produced); ratio_nn: mask_mse / nn_mse; train_mask_iou: IoU of "
    "the masks the self-model learned from; n: jobs averaged (seeds)."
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


def build_figures(df: pd.DataFrame) -> dict[str, bytes]:
    """Every figure the sweep's data allows, as PNG bytes, by name."""
    figs = dict(F.mask_mse_figures(df))
    seg = F.segmentation_figure(T.segmentation_table(df))
    if seg is not None:
        figs["segmentation"] = seg
    tasks = F.task_figure(T.task_table(df))
    if tasks is not None:
        figs["tasks"] = tasks
    return {name: F.figure_png(fig) for name, fig in figs.items()}


def render_html(df: pd.DataFrame, pngs: dict[str, bytes], sweep_dir: str | os.PathLike | None = None) -> str:
    """The report page for the gathered table ``df`` and its figures ``pngs``."""
    sections = []
    problems = df[df["status"] != "ok"]
    if len(problems):
        cols = [c for c in ("job", "status", "error_type", "error", "overrides") if c in problems]
        sections.append(_section("Jobs without results", table_html(problems[cols])))
    main = T.main_table(df)
    if not main.empty:
        mse_figs = [figure_html(n, b) for n, b in pngs.items() if n.startswith("mask_mse_")]
        side = [f"<h3>{html.escape(title)}</h3>" + table_html(T.by_pipeline(main, value))
                for value, title in (("mask_mse", "mask MSE by pipeline"),
                                     ("vs_clean", "mask MSE / clean-image mask MSE by pipeline"),
                                     ("chamfer_vs_clean", "3-D Chamfer error / clean-image Chamfer error "
                                                          "by pipeline"))
                if value in main]
        sections.append(_section("Self-model: mask MSE per pipeline and corruption", *side, *mse_figs,
                                 "<h3>all numbers</h3>", table_html(main), _note(MAIN_NOTE)))
    masks = T.pipeline_mask_table(df)
    if not masks.empty:
        sections.append(_section("Masks fed to the self-model (IoU against ground truth, per pipeline)",
                                 table_html(masks)))
    seg = T.segmentation_table(df)
    if not seg.empty:
        show = seg if seg["job"].nunique() > 1 else seg.drop(columns="job")
        parts = [f"<h3>background: {html.escape(str(bg))}</h3>" + table_html(rows.drop(columns="background"))
                 for bg, rows in show.groupby("background", sort=True)]
        if "segmentation" in pngs:
            parts.append(figure_html("segmentation", pngs["segmentation"]))
        sections.append(_section("Segmentation: colour threshold against the learned segmenter (Table I)",
                                 _note("IoU and F1 of the robot mask against ground truth."), *parts))
    den = T.denoise_table(df)
    if not den.empty:
        sections.append(_section(
            "Denoising (model=denoise)",
            _note("_noisy: the corrupted image before the filter; boundary_f1, iou and f1 are of FFKSM's "
                  "colour-threshold mask of the image against ground truth."),
            table_html(den),
        ))
    tasks = T.task_table(df)
    if not tasks.empty:
        parts = [table_html(tasks)]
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
    df: pd.DataFrame, out_dir: str | os.PathLike, sweep_dir: str | os.PathLike | None = None
) -> Path:
    """Write ``report.html``, ``results.csv`` (one row per job), ``summary.csv`` (the main table) and
    ``figures/<name>.png`` into ``out_dir``; returns the path of ``report.html``."""
    out = Path(out_dir)
    pngs = build_figures(df)
    for old in (out / "figures").glob("*.png"):
        if old.stem not in pngs:  # a figure an earlier report drew from data that is gone
            old.unlink()
    for name, png in pngs.items():
        atomic_write_bytes(out / "figures" / f"{name}.png", png)
    atomic_write_text(out / "results.csv", df.to_csv(index=False))
    atomic_write_text(out / "summary.csv", T.main_table(df).to_csv(index=False))
    return atomic_write_text(out / "report.html", render_html(df, pngs, sweep_dir))

"""``python -m selfmodel.report sweep_dir=DIR [out_dir=DIR] [figures_dir=DIR] [wandb=PROJECT]``: gather a sweep,
print its main table and its claims, write the report (default into SWEEP_DIR/report/), and copy its figures into
``figures_dir`` / log its tables to wandb when asked (:mod:`selfmodel.report.publish`).

The arguments are Hydra overrides of ``conf/report.yaml``; a bad directory or argument ends with one line on
stderr and exit code 2 (:mod:`selfmodel.base.commands`).
"""

from __future__ import annotations

import sys
from pathlib import Path

import pandas as pd
from omegaconf import DictConfig
from rich.console import Console
from rich.table import Table

from selfmodel.base.commands import run_command
from selfmodel.report.gather import gather
from selfmodel.report.html import write_report
from selfmodel.report.publish import copy_figures, log_to_wandb
from selfmodel.report.study import study_tables
from selfmodel.report.tables import status_counts

# The main table's columns printed on the terminal (the report has them all).
PRINTED = ("model", "data", "variant", "experiment", "pipeline", "background", "camera", "noise", "level", "seeds",
           "mask_mse", "vs_clean", "vs_clean_lo", "vs_clean_hi", "vs_clean_pipeline", "ratio_nn", "train_mask_iou",
           "chamfer_vs_clean")


def rich_table(table: pd.DataFrame, title: str) -> Table:
    out = Table(title=title)
    for col in table.columns:
        out.add_column(str(col), justify="right" if pd.api.types.is_numeric_dtype(table[col]) else "left")
    for _, row in table.iterrows():
        out.add_row(*("–" if pd.isna(v) else f"{v:.4g}" if isinstance(v, float) else str(v) for v in row))
    return out


USAGE = "python -m selfmodel.report sweep_dir=DIR [out_dir=DIR] [figures_dir=DIR] [wandb=PROJECT]  (docs/report.md)"


def report_from_config(cfg: DictConfig, choices: dict | None = None) -> int:
    """Gather ``cfg.sweep_dir``, print the job counts, failures and main table, write the report."""
    sweep_dir = str(cfg.sweep_dir)
    df = gather(sweep_dir)
    out = Path(cfg.out_dir) if cfg.out_dir is not None else Path(sweep_dir) / "report"
    console = Console(width=None if sys.stdout.isatty() else 160)
    counts = status_counts(df)
    console.print(f"{len(df)} jobs: " + ", ".join(f"{n} {s}" for s, n in counts.items()))
    for _, row in df[df["status"] == "failed"].iterrows():
        console.print(f"  [red]failed[/red] {row['job']}: {row['error_type']}: {row['error']}", markup=True,
                      highlight=False)
    tables = study_tables(df)
    table = tables.main
    if table.empty:
        console.print("no job wrote test/mask_mse; see the report for the other tables")
    else:
        shown = table[[c for c in PRINTED if c in table]]
        console.print(rich_table(shown, "self-model: mask MSE per pipeline and corruption (95 % intervals)"))
    if not tables.marks.empty:
        console.print(rich_table(tables.marks, "claims: cells where each holds / fails / ties at 95 %"))
    path = write_report(df, out, sweep_dir, tables)
    console.print(f"report: {path}  (per-job table: {path.parent / 'results.csv'})", highlight=False)
    if cfg.get("figures_dir") is not None:
        drawn = {f.stem: f.read_bytes() for f in sorted((path.parent / "figures").glob("*.png"))}
        copied = copy_figures(drawn, cfg.figures_dir)
        console.print(f"figures: {len(copied)} copied into {cfg.figures_dir} (study_<name>.png)", highlight=False)
    if cfg.get("wandb") is not None:
        run = log_to_wandb(tables, str(cfg.wandb), out)
        console.print(f"wandb: the tables logged to project {cfg.wandb} ({run})", highlight=False)
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m selfmodel.report``; ``argv`` (default ``sys.argv[1:]``) holds the overrides."""
    return run_command("report", report_from_config, argv, usage=USAGE)


if __name__ == "__main__":
    sys.exit(main())

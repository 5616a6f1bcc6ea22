"""``python -m selfmodel.report SWEEP_DIR [--out DIR]``: gather a sweep, print its main table, write the
report (default into SWEEP_DIR/report/). A bad directory ends with one line on stderr and exit code 2."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import pandas as pd
from rich.console import Console
from rich.table import Table

from selfmodel.report.gather import gather
from selfmodel.report.html import write_report
from selfmodel.report.tables import main_table, status_counts

# The main table's columns printed on the terminal (the report has them all).
PRINTED = ("model", "data", "variant", "experiment", "pipeline", "background", "noise", "level", "n",
           "mask_mse", "vs_clean", "nn_mse", "random_mse", "iou", "train_mask_iou", "chamfer_vs_clean")


def rich_table(table: pd.DataFrame, title: str) -> Table:
    out = Table(title=title)
    for col in table.columns:
        out.add_column(str(col), justify="right" if pd.api.types.is_numeric_dtype(table[col]) else "left")
    for _, row in table.iterrows():
        out.add_row(*("–" if pd.isna(v) else f"{v:.4g}" if isinstance(v, float) else str(v) for v in row))
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m selfmodel.report", description=__doc__.split("\n")[0])
    parser.add_argument("sweep_dir", help="a Hydra multirun folder (train.py -m ...) or a folder of them")
    parser.add_argument("--out", default=None, help="where to write the report (default: SWEEP_DIR/report)")
    args = parser.parse_args(argv)
    try:
        df = gather(args.sweep_dir)
    except (ValueError, FileNotFoundError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    out = Path(args.out) if args.out is not None else Path(args.sweep_dir) / "report"
    console = Console(width=None if sys.stdout.isatty() else 160)
    counts = status_counts(df)
    console.print(f"{len(df)} jobs: " + ", ".join(f"{n} {s}" for s, n in counts.items()))
    for _, row in df[df["status"] == "failed"].iterrows():
        console.print(f"  [red]failed[/red] {row['job']}: {row['error_type']}: {row['error']}", markup=True,
                      highlight=False)
    table = main_table(df)
    if table.empty:
        console.print("no job wrote test/mask_mse; see the report for the other tables")
    else:
        shown = table[[c for c in PRINTED if c in table]]
        console.print(rich_table(shown, "self-model: mask MSE per pipeline and corruption"))
    path = write_report(df, out, args.sweep_dir)
    console.print(f"report: {path}  (per-job table: {path.parent / 'results.csv'})", highlight=False)
    return 0


if __name__ == "__main__":
    sys.exit(main())

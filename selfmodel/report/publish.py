"""Where a report goes besides its own folder: its figures copied into a docs folder (``figures_dir=``), and its
tables logged to a wandb run (``wandb=PROJECT``), the same numbers as ``summary.csv`` and ``claims.csv``.

The wandb run logs the main table and the claims as ``wandb.Table`` s (``report/main``, ``report/claims``) and
every number of the main table as a summary key ``<pipeline>/<background>/<noise>/<level>/<column>`` (with
``<axis>=<value>/`` in front for every other axis the table keeps apart), every claim's mark and interval as
``claim/<claim>/<background>/<noise>/<level>/{mark,estimate,lo,hi}``. It runs offline without a wandb key
(``wandb sync`` uploads it later), in ``OUT_DIR/wandb``.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import pandas as pd
import wandb

from selfmodel.base.atomic import atomic_write_bytes
from selfmodel.report.study import StudyTables
from selfmodel.training.loggers import wandb_has_credentials

FIGURE_PREFIX = "study_"
KEY_AXES = ("model", "data", "variant", "experiment", "camera", "pipeline", "background", "noise", "level")


def copy_figures(pngs: dict[str, bytes], figures_dir: str | os.PathLike) -> list[Path]:
    """Write every figure into ``figures_dir`` as ``study_<name>.png`` (atomically, replacing an older copy);
    returns the paths."""
    return [atomic_write_bytes(Path(figures_dir) / f"{FIGURE_PREFIX}{name}.png", png) for name, png in pngs.items()]


def _cell_key(row: pd.Series, columns) -> str:
    parts = [f"{a}={row[a]}" for a in ("model", "data", "variant", "experiment", "camera")
             if a in columns and pd.notna(row[a])]
    level = row["level"]
    parts += [str(row.get("pipeline", "")), str(row["background"]), str(row["noise"]),
              "" if pd.isna(level) else f"{level:g}"]
    return "/".join(p for p in parts if p)


def summary_items(tables: StudyTables) -> dict[str, float | str]:
    """The flat summary a wandb run of the report gets (see the module docstring); NaN numbers left out."""
    items: dict[str, float | str] = {}
    main = tables.main
    for _, row in main.iterrows():
        key = _cell_key(row, main.columns)
        for column in main.columns:
            value = row[column]
            if column in KEY_AXES or not isinstance(value, (int, float)) or isinstance(value, bool):
                continue
            if math.isfinite(float(value)):
                items[f"{key}/{column}"] = float(value)
    for _, row in tables.claims.iterrows():
        key = f"claim/{row['claim']}/" + _cell_key(row, tables.claims.columns)
        items[f"{key}/mark"] = str(row["mark"])
        for column in ("estimate", "lo", "hi"):
            if math.isfinite(float(row[column])):
                items[f"{key}/{column}"] = float(row[column])
    return items


def _table(frame: pd.DataFrame) -> wandb.Table:
    data = [[None if isinstance(v, float) and not math.isfinite(v) else v for v in row]
            for row in frame.astype(object).itertuples(index=False)]
    return wandb.Table(columns=[str(c) for c in frame.columns], data=data)


def log_to_wandb(tables: StudyTables, project: str, out_dir: str | os.PathLike, name: str = "report") -> Path:
    """Log the report's tables to a new wandb run of ``project`` (offline without a key); returns the run's
    folder (``OUT_DIR/wandb/...``)."""
    root = Path(out_dir)
    root.mkdir(parents=True, exist_ok=True)
    os.environ.setdefault("WANDB_SILENT", "true")
    mode = "online" if wandb_has_credentials() else "offline"
    run = wandb.init(project=project, name=name, job_type="report", dir=str(root), mode=mode, reinit="finish_previous")
    try:
        run.log({"report/main": _table(tables.main), "report/claims": _table(tables.claims)})
        run.summary.update(summary_items(tables))
        folder = Path(run.dir).parent
    finally:
        run.finish()
    return folder


__all__ = ["FIGURE_PREFIX", "copy_figures", "log_to_wandb", "summary_items"]

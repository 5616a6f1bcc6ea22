"""The study report: gather a Hydra sweep into one table, draw the paper's figures, write an HTML report.

    python -m selfmodel.report sweep_dir=multirun/2026-01-01_12-00-00   # -> multirun/.../report/report.html

Example:
    >>> from selfmodel.report import gather, write_report
    >>> df = gather("multirun/2026-01-01_12-00-00")   # one row per job: status, axes, every metric  # doctest: +SKIP
    >>> write_report(df, "out/")                      # report.html, results.csv, summary.csv, figures  # doctest: +SKIP
"""

from __future__ import annotations

import os
from pathlib import Path

from selfmodel.report.gather import gather
from selfmodel.report.html import write_report
from selfmodel.report.tables import main_table


def make_report(sweep_dir: str | os.PathLike, out_dir: str | os.PathLike | None = None) -> Path:
    """Gather ``sweep_dir`` and write its report into ``out_dir`` (default ``sweep_dir/report``); returns the
    path of ``report.html``."""
    df = gather(sweep_dir)
    out = Path(out_dir) if out_dir is not None else Path(sweep_dir) / "report"
    return write_report(df, out, sweep_dir)


__all__ = ["gather", "main_table", "make_report", "write_report"]

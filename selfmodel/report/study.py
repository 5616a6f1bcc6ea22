"""Every table of the report, made once from a gathered sweep: the HTML page, the CSV files and the wandb summary
are all written from this one :class:`StudyTables`, so they carry the same numbers."""

from __future__ import annotations

from dataclasses import dataclass

import pandas as pd

from selfmodel.report import tables as T
from selfmodel.report.claims import claims_table, crossings, mark_counts


@dataclass(frozen=True)
class StudyTables:
    """``main``: the self-model cells with their intervals; ``claims``: each claim per cell with its mark;
    ``marks``: the marks counted per claim; ``crossings``: where FFKSM's rise over its clean error reaches the
    paper's 3x, per protocol; ``tasks``, ``segmentation``, ``denoise``: the other tables."""

    main: pd.DataFrame
    claims: pd.DataFrame
    marks: pd.DataFrame
    crossings: pd.DataFrame
    tasks: pd.DataFrame
    segmentation: pd.DataFrame
    denoise: pd.DataFrame


def study_tables(df: pd.DataFrame) -> StudyTables:
    """The report's tables of the gathered sweep ``df`` (:func:`selfmodel.report.gather.gather`)."""
    main = T.main_table(df)
    claims = claims_table(main, T.ok_rows(df, needs="test/mask_mse"), df.attrs.get("per_pose", {}))
    return StudyTables(main=main, claims=claims, marks=mark_counts(claims), crossings=crossings(main),
                       tasks=T.task_table(df),
                       segmentation=T.segmentation_table(df), denoise=T.denoise_table(df))


__all__ = ["StudyTables", "study_tables"]

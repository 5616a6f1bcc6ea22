"""What a self-model's scoring leaves beside ``metrics.json`` for the study report: every test pose's errors
(``test_per_pose.csv``) and a few example frames (``test_examples.npz``).

The report bootstraps its intervals over test poses (``selfmodel.report.stats``), so it needs each pose's error,
not only their mean; the mask grids of the report need the corrupted image, the pipeline's mask and the truth of a
few poses. Both files are written atomically, before ``metrics.json``: a job whose ``metrics.json`` exists has them.

``test_per_pose.csv`` holds one row per test pose, in the test split's order (pose ``k`` is the same pose in every
job of one data seed, so two jobs' rows pair up by ``pose``): ``pose`` and the columns of :data:`COLUMNS` that
the job scored; a 3-D column is empty beyond the ``n_3d_poses`` scored in 3-D.

Example:
    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> _ = write_per_pose(d, {"mask_mse": [0.5, 0.25], "chamfer_l2": [0.1]})
    >>> read_per_pose(d)["mask_mse"].tolist(), read_per_pose(d)["chamfer_l2"].tolist()
    ([0.5, 0.25], [0.1, nan])
"""

from __future__ import annotations

import csv
import io
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from selfmodel.base.atomic import atomic_write, atomic_write_text

PER_POSE_FILE = "test_per_pose.csv"
EXAMPLES_FILE = "test_examples.npz"

#: The per-pose columns, each the per-pose value behind the ``test/<column>`` mean of ``metrics.json``.
COLUMNS: tuple[str, ...] = (
    # 2-D, every test pose: against the clean truth, then against the masks the job's own pipeline makes
    # from the corrupted test images (the second scoring protocol)
    "mask_mse", "nn_mask_mse", "random_mask_mse",
    "mask_mse_vs_pipeline", "nn_mask_mse_vs_pipeline", "random_mask_mse_vs_pipeline",
    "visible_mask_mse",
    # 3-D, the first n_3d_poses test poses
    "chamfer_l2", "point_mse", "voxel_iou", "ee_error_m", "ee_farthest_error_m",
)


def write_per_pose(out_dir: str | os.PathLike, columns: Mapping[str, Sequence[float]]) -> Path:
    """Write ``columns`` (name -> one value per pose, from pose 0; names from :data:`COLUMNS`) as
    ``out_dir/test_per_pose.csv``, atomically; a shorter column leaves its later rows empty."""
    unknown = sorted(set(columns) - set(COLUMNS))
    if unknown:
        raise ValueError(f"per-pose columns {unknown} are not among {', '.join(COLUMNS)}")
    names = [c for c in COLUMNS if c in columns]
    values = {c: np.asarray(columns[c], dtype=float).reshape(-1) for c in names}
    n = max((len(v) for v in values.values()), default=0)
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(["pose", *names])
    for k in range(n):
        row = [str(k)]
        for c in names:
            v = values[c][k] if k < len(values[c]) else math.nan
            row.append("" if not math.isfinite(v) else repr(float(v)))
        writer.writerow(row)
    return atomic_write_text(Path(out_dir) / PER_POSE_FILE, buf.getvalue())


def read_per_pose(job_dir: str | os.PathLike) -> dict[str, np.ndarray] | None:
    """The columns of ``job_dir/test_per_pose.csv`` (``pose`` included) as float arrays, NaN where a row is
    empty; None when the job has no such file or it cannot be read."""
    path = Path(job_dir) / PER_POSE_FILE
    try:
        with open(path, encoding="utf-8", newline="") as f:
            rows = list(csv.reader(f))
    except OSError:
        return None
    if not rows or rows[0][:1] != ["pose"]:
        return None
    header, body = rows[0], rows[1:]
    try:
        table = np.array([[float(v) if v != "" else math.nan for v in row] for row in body], dtype=float)
    except ValueError:
        return None
    table = table.reshape(len(body), len(header))
    return {name: table[:, i] for i, name in enumerate(header)}


def write_examples(
    out_dir: str | os.PathLike, image: np.ndarray, pipeline_mask: np.ndarray, truth: np.ndarray, pred: np.ndarray
) -> Path:
    """Write the first poses' corrupted test image (N, H, W, 3) uint8, the pipeline's mask of it (N, H, W) bool,
    the true mask (N, H, W) bool and the self-model's silhouette (N, H, W) in [0, 1] as
    ``out_dir/test_examples.npz`` (compressed, atomically)."""
    arrays = {"image": np.asarray(image, np.uint8), "pipeline_mask": np.asarray(pipeline_mask, bool),
              "truth": np.asarray(truth, bool), "pred": np.asarray(pred, np.float16)}
    n = {len(a) for a in arrays.values()}
    if len(n) != 1:
        raise ValueError(f"example arrays hold different numbers of poses: {sorted(n)}")
    return atomic_write(Path(out_dir) / EXAMPLES_FILE, lambda f: np.savez_compressed(f, **arrays))


def read_examples(job_dir: str | os.PathLike) -> dict[str, np.ndarray] | None:
    """The arrays :func:`write_examples` wrote (``image``, ``pipeline_mask``, ``truth``, ``pred``), or None."""
    path = Path(job_dir) / EXAMPLES_FILE
    try:
        with np.load(path) as data:
            return {k: data[k] for k in ("image", "pipeline_mask", "truth", "pred")}
    except (OSError, KeyError, ValueError):
        return None


__all__ = ["COLUMNS", "EXAMPLES_FILE", "PER_POSE_FILE", "read_examples", "read_per_pose", "write_examples",
           "write_per_pose"]

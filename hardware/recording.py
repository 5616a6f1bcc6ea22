"""The on-disk recording format: append-only, crash-safe, validated on read.

A recording is a folder::

    manifest.json     format, version, joint names, resolution, seed, arm and camera configuration, sessions,
                      base_in_mask (whether the masks of its frames hold the arm's static base; absent: false)
    joints.csv        index, q0..q{n-1} (measured, rad), goal0..goal{n-1} (commanded, rad), timestamp (unix s)
    frames/000000.png one RGB frame per row, resolution × resolution

Frame i is written atomically (temporary file, fsync, rename) *before* row i is appended and fsynced, so a
row never exists without its frame. A killed recorder leaves at most a truncated last line and an orphan
frame or temporary file; :class:`RecordingWriter` repairs both when it resumes (and never appends a row the
reader would refuse). :func:`read_recording` refuses anything else with a one-line error naming the file:
besides a damaged table or a missing frame, a
measured or commanded angle outside the manifest's ``arm.limits`` (by more than :data:`ANGLE_TOLERANCE`; the
simulated arm's ±π/2 for a manifest without them, i.e. not written by ``hardware.record``) and a
timestamp that does not increase. :meth:`Recording.load_frames` warns, with counts, about near-uniform
frames (black, blown out or flat: a lens cap, a lamp, a camera that lost its exposure).

Resuming refuses any change of what the frames mean (:func:`resume_difference`): seed, pose rule, source,
resolution, joint set, the arm's calibration (offsets, directions), limits and rest pose, and the camera
settings (stored as structured values, never a repr).
"""

from __future__ import annotations

import datetime
import io
import json
import math
import os
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

from selfmodel.base.atomic import atomic_write_bytes, atomic_write_json

FORMAT = "selfmodel-recording"
VERSION = 1
MANIFEST, JOINTS, FRAMES = "manifest.json", "joints.csv", "frames"
# manifest keys that must agree when a recording is resumed (arm: only the keys that change what q means)
RESUME_KEYS = ("format", "version", "joint_names", "resolution", "seed", "poses", "source", "camera", "base_in_mask")
# manifest keys that older recordings lack, and the value they mean
MANIFEST_DEFAULTS = {"base_in_mask": False}
ARM_RESUME_KEYS = ("ids", "joint_names", "offsets", "directions", "limits", "rest")
# how far (rad) a stored angle may lie outside the manifest's arm.limits: overshoot and settling, no more
ANGLE_TOLERANCE = 0.05
# the simulated arm's joint range (sim.arm.JOINT_LIMITS), for manifests without arm.limits
SIM_JOINT_LIMIT = math.pi / 2
# a frame whose grey levels have a standard deviation below this (0..255 scale) is near-uniform
UNIFORM_STD = 3.0


def _plain(value: Any) -> Any:
    """JSON's view of a value (tuples become lists), so a new manifest compares equal to a stored one."""
    return json.loads(json.dumps(value))


def first_difference(old: Any, new: Any, key: str) -> tuple[str, Any, Any] | None:
    """The first setting (dotted key) where two nested manifest values differ, with both values."""
    if isinstance(old, dict) and isinstance(new, dict):
        for k in sorted(set(old) | set(new), key=str):
            if (d := first_difference(old.get(k), new.get(k), f"{key}.{k}")) is not None:
                return d
        return None
    return None if old == new else (key, old, new)


def resume_difference(stored: dict[str, Any], new: dict[str, Any]) -> tuple[str, Any, Any] | None:
    """The first setting that differs between a stored manifest and the one a resumed session would write."""
    new = _plain(new)
    for key in RESUME_KEYS:
        default = MANIFEST_DEFAULTS.get(key)
        if (d := first_difference(stored.get(key, default), new.get(key, default), key)) is not None:
            return d
    old_arm, new_arm = stored.get("arm") or {}, new.get("arm") or {}
    for key in ARM_RESUME_KEYS:
        if (d := first_difference(old_arm.get(key), new_arm.get(key), f"arm.{key}")) is not None:
            return d
    return None


def uniform_frames(frames: np.ndarray) -> dict[str, np.ndarray]:
    """Indices of near-uniform frames among (N, H, W, 3) uint8: ``black``, ``blown_out`` and ``flat`` (the rest)."""
    grey = frames.astype(np.float32).mean(axis=-1).reshape(len(frames), -1)
    std, mean = grey.std(axis=1), grey.mean(axis=1)
    uniform = std < UNIFORM_STD
    return {
        "black": np.flatnonzero(uniform & (mean < 40)),
        "blown_out": np.flatnonzero(uniform & (mean > 215)),
        "flat": np.flatnonzero(uniform & (mean >= 40) & (mean <= 215)),
    }


def csv_header(n_joints: int) -> list[str]:
    return ["index", *(f"q{j}" for j in range(n_joints)), *(f"goal{j}" for j in range(n_joints)), "timestamp"]


def frame_name(index: int) -> str:
    return f"{index:06d}.png"


def encode_png(frame: np.ndarray) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(frame, "RGB").save(buf, format="PNG", compress_level=1)
    return buf.getvalue()


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


@dataclass
class Recording:
    """A validated recording. Arrays: ``q`` and ``goal`` (N, n_joints) float32 rad, ``timestamp`` (N,)."""

    path: Path
    manifest: dict[str, Any]
    q: np.ndarray
    goal: np.ndarray
    timestamp: np.ndarray

    def __len__(self) -> int:
        return len(self.q)

    @property
    def resolution(self) -> int:
        return int(self.manifest["resolution"])

    def frame_path(self, index: int) -> Path:
        return self.path / FRAMES / frame_name(index)

    def load_frame(self, index: int) -> np.ndarray:
        """Frame ``index``: (H, W, 3) uint8 RGB; ValueError naming the file if corrupt or the wrong size."""
        path = self.frame_path(index)
        try:
            with Image.open(path) as im:
                im.load()
                frame = np.array(im.convert("RGB") if im.mode != "RGB" else im)
        except FileNotFoundError:
            raise FileNotFoundError(f"missing frame {path} (row {index} of {self.path / JOINTS})") from None
        except (OSError, SyntaxError, ValueError) as e:
            raise ValueError(f"corrupt image {path}: {e}") from None
        expected = (self.resolution, self.resolution, 3)
        if frame.shape != expected:
            raise ValueError(f"image {path} has shape {frame.shape}; manifest.json says {expected}")
        return frame

    def load_frames(self) -> np.ndarray:
        """All frames, (N, H, W, 3) uint8; warns (counts and the first file) if some are near-uniform."""
        out = np.empty((len(self), self.resolution, self.resolution, 3), np.uint8)
        for i in range(len(self)):
            out[i] = self.load_frame(i)
        bad = uniform_frames(out)
        n_bad = sum(len(v) for v in bad.values())
        if n_bad:
            first = min(int(v[0]) for v in bad.values() if len(v))
            warnings.warn(
                f"{self.path}: {n_bad} of {len(self)} frames are near-uniform ({len(bad['black'])} black, "
                f"{len(bad['blown_out'])} blown out, {len(bad['flat'])} flat; first {self.frame_path(first)}): "
                "check the camera, its exposure and the lighting",
                stacklevel=2,
            )
        return out


def read_manifest(path: Path) -> dict[str, Any]:
    file = path / MANIFEST
    if not path.is_dir():
        raise FileNotFoundError(f"recording folder {path} does not exist")
    if not file.is_file():
        raise FileNotFoundError(f"{file} is missing: {path} is not a recording")
    try:
        manifest = json.loads(file.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ValueError(f"{file} is not valid JSON: {e}") from None
    if manifest.get("format") != FORMAT or manifest.get("version") != VERSION:
        raise ValueError(
            f"{file} has format {manifest.get('format')!r} version {manifest.get('version')!r}; "
            f"expected {FORMAT!r} version {VERSION}"
        )
    for key in ("joint_names", "resolution"):
        if key not in manifest:
            raise ValueError(f"{file} lacks the key {key!r}")
    if not isinstance(manifest.get("base_in_mask", False), bool):
        raise ValueError(f"{file} has base_in_mask: {manifest['base_in_mask']!r}; allowed: true, false")
    return manifest


def _parse_rows(file: Path, n_joints: int) -> tuple[np.ndarray, bool]:
    """Complete rows of joints.csv as (N, 2n+2) float64, and whether a truncated last line was dropped."""
    if not file.is_file():
        raise FileNotFoundError(f"{file} is missing")
    text = file.read_text()
    lines = text.split("\n")
    truncated = lines[-1] != ""
    body = lines[1:-1] if not truncated else lines[1:]
    header = lines[0].split(",") if lines[0] else []
    expected = csv_header(n_joints)
    if header != expected:
        n_cols = sum(1 for h in header if h.startswith("q") and h[1:].isdigit())
        raise ValueError(
            f"{file} header has {n_cols} joint columns ({','.join(header)}); manifest.json says {n_joints} "
            f"joints, header must be {','.join(expected)}"
        )
    if truncated and len(lines) == 1:
        raise ValueError(f"{file} header line is truncated")
    rows = []
    for k, line in enumerate(body):
        lineno = k + 2
        fields = line.split(",")
        if truncated and k == len(body) - 1:  # no newline: the append was interrupted, whatever it holds
            return np.asarray(rows, np.float64).reshape(-1, len(expected)), True
        if len(fields) != len(expected):
            raise ValueError(f"{file} line {lineno} has {len(fields)} fields, expected {len(expected)}")
        try:
            values = [float(f) for f in fields]
        except ValueError:
            raise ValueError(f"{file} line {lineno} is not numeric: {line!r}") from None
        if not all(np.isfinite(values)) or values[0] != k:
            raise ValueError(
                f"{file} line {lineno} has index {fields[0]} or a non-finite value; expected index {k}"
            )
        rows.append(values)
    return np.asarray(rows, np.float64).reshape(-1, len(expected)), False


def angle_limits(path: Path, manifest: dict[str, Any], n: int) -> np.ndarray:
    """(n, 2) rad that every stored angle must lie in (give or take ANGLE_TOLERANCE): the manifest's arm.limits,
    or the simulated arm's joint range for a manifest without them."""
    limits = (manifest.get("arm") or {}).get("limits")
    if limits is None:  # not made by hardware.record: the simulated arm's joint range
        limits = [[-SIM_JOINT_LIMIT, SIM_JOINT_LIMIT]] * n
    try:
        lim = np.asarray(limits, dtype=np.float64)
    except (TypeError, ValueError):
        lim = np.zeros(0)
    if lim.shape != (n, 2):
        raise ValueError(
            f"{path / MANIFEST} has arm.limits {limits!r}; need {n} [low, high] pairs in radians to check the angles"
        )
    return lim


def _outside(
    where: Callable[[int], str], manifest: dict[str, Any], lim: np.ndarray, name: str, q: np.ndarray, cause: str,
) -> None:
    """ValueError for the first angle of ``q`` (N, n) outside ``lim``: ``where(i)`` names its row i (a file and
    line, or a row to append), ``cause`` the likely reason."""
    outside = (q < lim[:, 0] - ANGLE_TOLERANCE) | (q > lim[:, 1] + ANGLE_TOLERANCE)
    if outside.any():
        i, j = (int(v) for v in np.argwhere(outside)[0])
        raise ValueError(
            f"{where(i)}: {name} angle of joint {j} ({manifest['joint_names'][j]}) = {q[i, j]:.4f} rad is outside "
            f"arm.limits [{lim[j, 0]:.4f}, {lim[j, 1]:.4f}] of {MANIFEST} (tolerance {ANGLE_TOLERANCE} rad): {cause}"
        )


def _check_values(path: Path, manifest: dict[str, Any], rows: np.ndarray, n: int) -> None:
    """Angles inside the manifest's arm.limits (within ANGLE_TOLERANCE), timestamps strictly increasing."""
    file = path / JOINTS
    lim = angle_limits(path, manifest, n)
    for name, cols in (("measured", slice(1, 1 + n)), ("commanded", slice(1 + n, 1 + 2 * n))):
        _outside(lambda i: f"{file} line {i + 2}", manifest, lim, name, rows[:, cols],
                 "wrong calibration or a corrupt table")
    ts = rows[:, -1]
    back = np.flatnonzero(np.diff(ts) <= 0)
    if len(back):
        k = int(back[0]) + 1
        raise ValueError(
            f"{file} line {k + 2}: timestamp {ts[k]:.6f} is not after the previous row's {ts[k - 1]:.6f}; "
            "rows must be in recording order"
        )


def read_recording(path: str | os.PathLike) -> Recording:
    """Open and validate a recording (manifest, joint table, every frame file present; frames decode lazily).

    Raises FileNotFoundError or ValueError, one line naming the file, for a missing or corrupt part.
    """
    path = Path(path)
    manifest = read_manifest(path)
    n = len(manifest["joint_names"])
    file = path / JOINTS
    rows, truncated = _parse_rows(file, n)
    if truncated:
        raise ValueError(
            f"{file} line {len(rows) + 2} is truncated (the recorder was interrupted); resume it with "
            f"`python -m hardware.record --out {path} ...` to repair the recording"
        )
    _check_values(path, manifest, rows, n)
    for i in range(len(rows)):
        frame = path / FRAMES / frame_name(i)
        if not frame.is_file():
            raise FileNotFoundError(f"missing frame {frame} (row {i} of {file})")
    return Recording(
        path=path,
        manifest=manifest,
        q=rows[:, 1 : 1 + n].astype(np.float32),
        goal=rows[:, 1 + n : 1 + 2 * n].astype(np.float32),
        timestamp=rows[:, -1].copy(),
    )


class RecordingWriter:
    """Creates a recording, or resumes one after the last complete row.

    Args:
        path: the recording folder.
        manifest: at least ``joint_names``, ``resolution``, ``seed``, ``source``; ``format``/``version`` are
            added. When resuming, the keys in :data:`RESUME_KEYS` must match the stored manifest.
    """

    def __init__(self, path: str | os.PathLike, manifest: dict[str, Any]) -> None:
        self.path = Path(path)
        self.n_joints = len(manifest["joint_names"])
        self.resolution = int(manifest["resolution"])
        new = {"format": FORMAT, "version": VERSION, **manifest}
        session = {"started": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")}
        self.last_timestamp = -np.inf
        if (self.path / MANIFEST).exists():
            stored = read_manifest(self.path)
            if (diff := resume_difference(stored, new)) is not None:
                key, old, now = diff
                raise ValueError(
                    f"cannot resume {self.path}: {key} is {now!r} now but {old!r} in {MANIFEST}; "
                    "use another out= folder or the same settings"
                )
            self.manifest = stored
            self._count = self._repair()
        else:
            if self.path.exists() and any(self.path.iterdir()):
                raise ValueError(f"{self.path} exists and is not a recording; choose an empty or new --out")
            (self.path / FRAMES).mkdir(parents=True, exist_ok=True)
            self.manifest = {**_plain(new), "sessions": []}
            atomic_write_bytes(self.path / JOINTS, (",".join(csv_header(self.n_joints)) + "\n").encode())
            self._count = 0
        self._limits = angle_limits(self.path, self.manifest, self.n_joints)
        session["start_index"] = self._count
        self.manifest["sessions"] = [*self.manifest.get("sessions", []), session]
        atomic_write_json(self.path / MANIFEST, self.manifest)
        self._csv = open(self.path / JOINTS, "a", encoding="utf-8")  # noqa: SIM115 - kept open for appends

    def _repair(self) -> int:
        """Drop a truncated last line and stale temporary files; return the number of complete rows."""
        file = self.path / JOINTS
        rows, truncated = _parse_rows(file, self.n_joints)
        if truncated:
            data = file.read_bytes()
            with open(file, "r+b") as f:
                f.truncate(data.rfind(b"\n") + 1)
                f.flush()
                os.fsync(f.fileno())
        (self.path / FRAMES).mkdir(exist_ok=True)
        for tmp in (self.path / FRAMES).glob(".*.tmp"):
            tmp.unlink()
        n = len(rows)
        if n:
            self.last_timestamp = float(rows[-1, -1])
        if n and not (self.path / FRAMES / frame_name(n - 1)).is_file():
            raise FileNotFoundError(f"missing frame {self.path / FRAMES / frame_name(n - 1)} (row {n - 1})")
        return n

    def __len__(self) -> int:
        return self._count

    def append(self, q: np.ndarray, goal: np.ndarray, frame: np.ndarray, timestamp: float) -> int:
        """Write the next frame, then its row; return its index. A row :func:`read_recording` would refuse (an
        angle outside the limits, a timestamp that does not increase) is refused here, and nothing written."""
        q, goal = np.asarray(q, np.float64), np.asarray(goal, np.float64)
        if q.shape != (self.n_joints,) or goal.shape != (self.n_joints,):
            raise ValueError(f"q and goal must have shape ({self.n_joints},), got {q.shape} and {goal.shape}")
        if frame.shape != (self.resolution, self.resolution, 3) or frame.dtype != np.uint8:
            raise ValueError(
                f"frame must be ({self.resolution}, {self.resolution}, 3) uint8, "
                f"got {frame.shape} {frame.dtype}"
            )
        for name, values in (("measured", q), ("commanded", goal)):
            _outside(lambda _: f"refusing row {self._count} of {self.path / JOINTS}", self.manifest, self._limits,
                     name, values[None], "wrong calibration or a bad measurement; nothing was written")
        if not float(f"{timestamp:.6f}") > self.last_timestamp:  # as stored: microseconds
            raise ValueError(
                f"timestamp {timestamp:.6f} is not after the last row's {self.last_timestamp:.6f} "
                f"in {self.path / JOINTS}"
            )
        i = self._count
        atomic_write_bytes(self.path / FRAMES / frame_name(i), encode_png(frame))
        _fsync_dir(self.path / FRAMES)  # the rename must be durable before the row that points at it
        values = [str(i), *(f"{v:.9g}" for v in q), *(f"{v:.9g}" for v in goal), f"{timestamp:.6f}"]
        self._csv.write(",".join(values) + "\n")
        self._csv.flush()
        os.fsync(self._csv.fileno())
        self._count += 1
        self.last_timestamp = float(f"{timestamp:.6f}")
        return i

    def close(self) -> None:
        self._csv.close()

    def __enter__(self) -> RecordingWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

"""Labelled image folders: the format of every held-out or hand-labelled set (``data=labelled data.path=DIR``).

Layout::

    DIR/frames/NNNNNN.png   RGB frames (any size, all the same)
    DIR/masks/NNNNNN.png    uint8, 255 = the arm's visible moving links, 0 = anything else
    DIR/joints.csv          index,q0,...,qN   (radians; one row per frame, the index names the files)
    DIR/families.csv        optional: index,family   (the condition each frame belongs to)
    DIR/recordings.csv      optional: index,recording   (frames of one recording share its id: one scene, one
                            camera; in index order they are in time order)

:func:`read_labelled` checks everything before anything is scored and fails with one line naming the file
(a missing frame or mask, a mask of another size than its frame, mask values other than 0 and 255, a bad row,
and a frame, mask or family row that joints.csv does not list: frames, masks and rows match one to one).
:func:`write_labelled` writes a set atomically (into a temporary folder renamed at the end) and never over an
existing one. :class:`LabelledDataModule` serves a folder as a test split, so
``evaluate.py model=segmenter ckpt_path=PATH data=labelled data.path=DIR`` scores any segmenter on it, per
family, beside the colour threshold.
"""

from __future__ import annotations

import csv
import io
import math
import os
import shutil
import tempfile
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from torch.utils.data import DataLoader, Subset

from selfmodel.data.cache import RenderSet
from selfmodel.data.frame_module import SPLIT_NAMES, camera_fingerprint, permuted_splits, split_counts
from selfmodel.data.sim import SimDataModule
from sim.arm import WORKSPACE_RADIUS
from sim.camera import CameraSpec

INDEX_DIGITS = 6


@dataclass
class LabelledSet:
    """A read folder: frames (N, H, W, 3) uint8, masks (N, H, W) bool, q (N, DOF) float32, the file indices
    (N,), the family of every frame (None without ``families.csv``) and the recording of every frame as
    (N,) int32 ids numbered in order of first appearance (None without ``recordings.csv``)."""

    frames: np.ndarray
    masks: np.ndarray
    q: np.ndarray
    indices: np.ndarray
    families: list[str] | None
    recordings: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.indices)

    def subset(self, rows: np.ndarray) -> LabelledSet:
        """The frames at positions ``rows`` (e.g. one recording's), in that order."""
        rows = np.asarray(rows)
        families = None if self.families is None else [self.families[int(i)] for i in rows]
        recordings = None if self.recordings is None else self.recordings[rows]
        return LabelledSet(self.frames[rows], self.masks[rows], self.q[rows], self.indices[rows], families,
                           recordings)


def _name(index: int) -> str:
    return f"{index:0{INDEX_DIGITS}d}.png"


def _read_csv(path: Path, first: str) -> list[list[str]]:
    try:
        rows = list(csv.reader(path.read_text().splitlines()))
    except (OSError, UnicodeDecodeError) as err:
        raise ValueError(f"{path}: cannot be read ({err})") from None
    rows = [r for r in rows if r and any(c.strip() for c in r)]
    if not rows or not rows[0] or rows[0][0].strip() != first:
        raise ValueError(f"{path}: the first line must be a header starting with '{first}'")
    return rows


def _read_joints(path: Path) -> tuple[np.ndarray, np.ndarray]:
    if not path.is_file():
        raise FileNotFoundError(f"{path} is missing: a labelled folder needs joints.csv (index,q0..qN)")
    rows = _read_csv(path, "index")
    header = [h.strip() for h in rows[0]]
    want = ["index", *[f"q{k}" for k in range(len(header) - 1)]]
    if header != want or len(header) < 2:
        raise ValueError(f"{path}: the header must be index,q0,...,qN, got {','.join(header)}")
    idx, q = [], []
    for line, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            raise ValueError(f"{path} line {line}: {len(row)} values, the header has {len(header)}")
        try:
            i = int(row[0])
            values = [float(v) for v in row[1:]]
        except ValueError:
            raise ValueError(f"{path} line {line}: an integer index and numbers expected, got {','.join(row)}") \
                from None
        if i < 0 or not all(math.isfinite(v) for v in values):
            raise ValueError(f"{path} line {line}: index must be >= 0 and angles finite, got {','.join(row)}")
        idx.append(i)
        q.append(values)
    if not idx:
        raise ValueError(f"{path}: no frames listed")
    if len(set(idx)) != len(idx):
        dup = next(i for i in idx if idx.count(i) > 1)
        raise ValueError(f"{path}: index {dup} is listed twice")
    return np.array(idx, np.int64), np.array(q, np.float32)


def _read_labels(path: Path, indices: np.ndarray, column: str) -> list[str] | None:
    """The ``column`` of every frame of ``indices`` from ``path`` (``index,<column>``), None without the file;
    a frame it does not list, an index joints.csv does not list or one listed twice fails naming the file."""
    if not path.exists():
        return None
    rows = _read_csv(path, "index")
    if [h.strip() for h in rows[0]] != ["index", column]:
        raise ValueError(f"{path}: the header must be index,{column}")
    found: dict[int, str] = {}
    for line, row in enumerate(rows[1:], start=2):
        if len(row) != 2 or not row[1].strip():
            raise ValueError(f"{path} line {line}: index,{column} expected, got {','.join(row)}")
        try:
            i = int(row[0])
        except ValueError:
            raise ValueError(f"{path} line {line}: the index must be an integer, got {row[0]!r}") from None
        if i in found:
            raise ValueError(f"{path} line {line}: index {i} is listed twice")
        found[i] = row[1].strip()
    missing = [int(i) for i in indices if int(i) not in found]
    if missing:
        raise ValueError(f"{path}: frame {missing[0]} (listed in joints.csv) has no {column}")
    unlisted = sorted(set(found) - {int(i) for i in indices})
    if unlisted:
        raise ValueError(f"{path}: index {unlisted[0]} has no row in {path.with_name('joints.csv')}; add its row "
                         f"or remove it from {path.name}")
    return [found[int(i)] for i in indices]


def _read_recordings(path: Path, indices: np.ndarray) -> np.ndarray | None:
    names = _read_labels(path, indices, "recording")
    if names is None:
        return None
    ids = {name: k for k, name in enumerate(dict.fromkeys(names))}
    return np.array([ids[name] for name in names], np.int32)


def _check_unlisted(root: Path, indices: np.ndarray) -> None:
    """Every file in ``frames/`` and ``masks/`` is the PNG of an index of joints.csv (hidden files aside), so no
    frame or mask on disk is silently left out."""
    names = {_name(int(i)) for i in indices}
    for folder in ("frames", "masks"):
        if not (root / folder).is_dir():
            continue
        for entry in sorted((root / folder).iterdir()):
            if entry.name.startswith(".") or entry.name in names:
                continue
            stem = entry.stem
            if entry.suffix.lower() == ".png" and stem.isdigit() and len(stem) == INDEX_DIGITS:
                raise ValueError(f"{entry} has no row in {root / 'joints.csv'} (index {int(stem)}); add its row "
                                 "or remove the file")
            raise ValueError(f"{entry} is not a frame of this folder: {folder}/ holds NNNNNN.png files named by "
                             "the indices of joints.csv; remove or rename it")


def _read_rgb(path: Path) -> np.ndarray:
    if not path.is_file():
        raise FileNotFoundError(f"{path} is missing (joints.csv lists its index)")
    arr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if arr is None:
        raise ValueError(f"{path} could not be decoded as an image")
    return cv2.cvtColor(arr, cv2.COLOR_BGR2RGB)


def read_mask(path: Path, shape: tuple[int, int]) -> np.ndarray:
    """(H, W) bool from a 0/255 mask PNG; ValueError naming the file if it is missing, another size than
    ``shape`` or holds other values."""
    if not path.is_file():
        raise FileNotFoundError(f"{path} is missing: every frame needs a mask (255 = arm, 0 = not)")
    arr = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if arr is None:
        raise ValueError(f"{path} could not be decoded as an image")
    if arr.ndim == 3:
        if arr.shape[2] == 4:
            arr = arr[..., :3]
        if not (arr == arr[..., :1]).all():
            raise ValueError(f"{path}: a mask must be grey (one channel, 0 or 255), it has colours")
        arr = arr[..., 0]
    if arr.shape != shape:
        raise ValueError(f"{path}: the mask is {arr.shape[1]}x{arr.shape[0]} but its frame is {shape[1]}x{shape[0]}")
    if ((arr != 0) & (arr != 255)).any():  # one pass; the values are listed only for the message
        values = np.unique(arr)
        bad = values[(values != 0) & (values != 255)]
        raise ValueError(f"{path}: mask values must be 0 or 255, found {int(bad[0])}"
                         f"{' and others' if bad.size > 1 else ''}")
    return arr == 255


def _read_pair(root: Path, index: int) -> tuple[np.ndarray | Exception, np.ndarray | Exception | None]:
    """Frame ``index`` and its mask (checked against the frame's size), or the error each raised."""
    try:
        rgb = _read_rgb(root / "frames" / _name(index))
    except (FileNotFoundError, ValueError) as err:
        return err, None
    try:
        return rgb, read_mask(root / "masks" / _name(index), rgb.shape[:2])
    except (FileNotFoundError, ValueError) as err:
        return rgb, err


def read_labelled(path: str | os.PathLike, threads: int | None = None) -> LabelledSet:
    """Read and check a labelled folder (see the module docstring); frames keep their size.

    The PNGs are decoded by ``threads`` threads (default: the CPUs this process may use, at most 4; OpenCV
    decodes without holding Python's lock); the checks run in index order, so the error raised is the one of
    the first bad frame, as when read one by one.
    """
    root = Path(path).expanduser()
    if not root.is_dir():
        raise FileNotFoundError(f"data.path {root} is not a folder (a labelled folder: frames/, masks/, joints.csv)")
    indices, q = _read_joints(root / "joints.csv")
    _check_unlisted(root, indices)
    families = _read_labels(root / "families.csv", indices, "family")
    recordings = _read_recordings(root / "recordings.csv", indices)
    n_threads = threads or min(4, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 1)
    pool = ThreadPoolExecutor(max_workers=max(1, n_threads))
    try:
        pairs = pool.map(lambda i: _read_pair(root, int(i)), indices)
        frames, masks = [], []
        for i, (rgb, mask) in zip(indices, pairs, strict=True):
            if isinstance(rgb, Exception):
                raise rgb
            if frames and rgb.shape != frames[0].shape:
                raise ValueError(f"{root / 'frames' / _name(int(i))}: {rgb.shape[1]}x{rgb.shape[0]}, the first frame "
                                 f"is {frames[0].shape[1]}x{frames[0].shape[0]}; all frames must be one size")
            if isinstance(mask, Exception):
                raise mask
            frames.append(rgb)
            masks.append(mask)
    finally:
        pool.shutdown(wait=True, cancel_futures=True)  # a bad frame stops the reading of those after it
    return LabelledSet(np.stack(frames), np.stack(masks), q, indices, families, recordings)


def write_labelled(
    path: str | os.PathLike, frames: np.ndarray, masks: np.ndarray, q: np.ndarray,
    families: list[str] | None = None, recordings: list | np.ndarray | None = None,
) -> Path:
    """Write a labelled folder at ``path`` (which must not exist yet); atomic: a temporary folder beside it
    is renamed when everything is written.

    Args:
        frames: (N, H, W, 3) uint8 RGB; masks: (N, H, W) bool; q: (N, DOF) radians; families: N names or None;
        recordings: N recording ids (frames of one recording in time order) or None.
    """
    out = Path(path).expanduser()
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise ValueError(f"{out} already exists and is not empty: choose a new folder (nothing is overwritten)")
    n = len(frames)
    if not (len(masks) == len(q) == n) or any(x is not None and len(x) != n for x in (families, recordings)):
        raise ValueError("write_labelled: frames, masks, q (and families, recordings) must have one entry per frame")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        (tmp / "frames").mkdir()
        (tmp / "masks").mkdir()
        for k in range(n):
            cv2.imwrite(str(tmp / "frames" / _name(k)), cv2.cvtColor(frames[k], cv2.COLOR_RGB2BGR))
            cv2.imwrite(str(tmp / "masks" / _name(k)), masks[k].astype(np.uint8) * 255)
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(["index", *[f"q{j}" for j in range(q.shape[1])]])
        for k in range(n):
            w.writerow([k, *[f"{float(v):.9g}" for v in q[k]]])
        (tmp / "joints.csv").write_text(buf.getvalue())
        if families is not None:
            (tmp / "families.csv").write_text("index,family\n" + "".join(f"{k},{f}\n" for k, f in enumerate(families)))
        if recordings is not None:
            (tmp / "recordings.csv").write_text(
                "index,recording\n" + "".join(f"{k},{r}\n" for k, r in enumerate(recordings)))
        if out.exists():
            out.rmdir()
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


def _resize(frames: np.ndarray, masks: np.ndarray, resolution: int) -> tuple[np.ndarray, np.ndarray]:
    h, w = frames.shape[1:3]
    if (h, w) == (resolution, resolution):
        return frames, masks
    if h != w:
        s = min(h, w)
        top, left = (h - s) // 2, (w - s) // 2
        frames, masks = frames[:, top : top + s, left : left + s], masks[:, top : top + s, left : left + s]
    interp = cv2.INTER_AREA if frames.shape[1] > resolution else cv2.INTER_LINEAR
    f = np.stack([cv2.resize(x, (resolution, resolution), interpolation=interp) for x in frames])
    m = np.stack([cv2.resize(x.astype(np.float32), (resolution, resolution), interpolation=interp) for x in masks])
    return f, m >= 0.5


LABELLED_SPLIT_STREAM = 96  # the permutation that splits a folder into train / val / test (``fractions``)


class LabelledDataModule(SimDataModule):
    """A labelled folder as data (``data=labelled data.path=DIR``).

    Without ``fractions`` every frame is in the test split, in index order: a held-out set that
    ``evaluate.py model=segmenter`` scores per family (asking for a training or validation split fails). With
    ``fractions`` (train, val, test shares; ``model=ffksm`` sets [0.8, 0.1, 0.1]) the frames are split by a
    permutation drawn from the seed, each split in index order: a recording of one scene, frames and joint
    angles, trains a self-model (``python train.py pipeline=ours data=labelled data.path=REC``). The folder's
    masks are the truth the self-model is scored against, never what it learns from: it learns from the
    pipeline's masks of the frames.

    Frames that are not square are centre-cropped, then resized to ``resolution`` (area interpolation when
    shrinking; the masks by the same area average, >= 0.5 is arm). The frames keep their own backgrounds
    (``background=`` is not applied) and are served as they are unless ``apply_noise`` adds the configured
    ``noise=`` (``model=segmenter`` sets ``noise=random``, which would otherwise corrupt them); without noise the
    frames are served from memory in this process (``num_workers`` is for the corruption). ``families`` (from
    ``families.csv``, of the test split's frames) lets scorers report each condition on its own
    (:meth:`family_loaders`); ``recordings.csv`` gives every split's frames their recording
    (:meth:`recordings`). ``robot`` (a robot file, ``sim/arm.xml`` for the project's arm) names the arm the folder
    shows: its simulated 3-D body and end-effector for the frames' joint angles then score the self-model (voxel
    IoU, Chamfer, end-effector error); it changes what is scored, never what is learned.
    """

    supports_grid = False  # composited backgrounds need white-wall renders, not labelled photographs

    def __init__(
        self, path: str, resolution: int = 100, seed: int = 0, background=None, noise=None, batch_size: int = 32,
        eval_batch_size: int = 32, num_workers: int = 0, motion_cue: bool = False, progress: bool = True,
        apply_noise: bool = False, recording_cue: bool = False, plate_window: int = 24,
        fractions: tuple[float, float, float] | None = None, fresh_each_epoch: bool = True,
        labelled: LabelledSet | None = None, n_train: int | None = None, n_val: int | None = None,
        n_test: int | None = None, robot: str | None = None,
    ) -> None:
        super().__init__(variant="intact", resolution=resolution, n_train=1, n_val=1, n_test=1, seed=seed,
                         robot=robot,
                         cache_dir=None, background=None, noise=noise if apply_noise else None,
                         batch_size=batch_size,
                         eval_batch_size=eval_batch_size, num_workers=num_workers if apply_noise else 0,
                         val_subset=None if fractions is None else 64,
                         motion_cue=False, progress=progress, fresh_each_epoch=fresh_each_epoch)
        if motion_cue:
            raise ValueError("data=labelled has no reference frames: data.motion_cue must be false")
        if labelled is None and (path is None or str(path) in ("", "???")):
            raise ValueError("data.path is not set: pass data.path=DIR (frames/, masks/, joints.csv)")
        # recording_cue and plate_window are accepted (one data config for training and scoring) and unused: a
        # recording segmenter makes its plates from its own first pass, never from the folder's masks.
        # n_train, n_val and n_test likewise: a folder holds the frames it holds (data.fractions splits them).
        del recording_cue, plate_window, n_train, n_val, n_test
        self.path = Path(path) if path is not None else Path("frames")
        # checked now: a bad folder fails before anything is scored
        self.labelled = labelled if labelled is not None else read_labelled(self.path)
        self.scored_robot = robot is not None
        if self.scored_robot and self.simulator.n_joints != self.n_joints:
            raise ValueError(f"data.robot {robot} has {self.simulator.n_joints} joints, {self.path / 'joints.csv'} "
                             f"{self.n_joints}: name the robot file the folder was recorded with")
        n = len(self.labelled)
        if fractions is None:
            self.split_indices = {"train": np.zeros(0, np.int64), "val": np.zeros(0, np.int64),
                                  "test": np.arange(n)}
        else:
            shares = tuple(float(f) for f in fractions)
            train, val, test = split_counts(n, (n, 0, 0), shares)
            if abs(sum(shares) - 1.0) < 1e-6:
                train = n - val - test  # every frame in a split: the rounding goes to training
            counts = dict(zip(SPLIT_NAMES, (train, val, test), strict=True))
            self.split_indices = permuted_splits(n, counts, seed, LABELLED_SPLIT_STREAM)
        self.counts = {k: len(v) for k, v in self.split_indices.items()}
        fam = self.labelled.families
        self.families = None if fam is None else [fam[int(i)] for i in self.split_indices["test"]]
        self.set_name = f"labelled:{self.path.name}"  # how scorers name the whole set

    @classmethod
    def from_set(cls, labelled: LabelledSet, **kwargs) -> LabelledDataModule:
        """A data module over frames already read (``labelled``: a folder's, or a subset of one); ``noise`` in
        ``kwargs`` corrupts them (``apply_noise``)."""
        kwargs.setdefault("progress", False)
        return cls(path=None, labelled=labelled, apply_noise=kwargs.get("noise") is not None, **kwargs)

    @property
    def simulator(self):
        if not getattr(self, "scored_robot", False):
            raise AttributeError("a labelled folder has no simulator (data.robot names one for 3-D scoring)")
        return super().simulator

    def virtual_frame(self):
        """Unknown: a folder carries no kinematics (the self-model checks the joint convention on its frames)."""
        return None

    @property
    def n_joints(self) -> int:
        return int(self.labelled.q.shape[1])

    @property
    def static_in_mask(self) -> bool:
        return False

    @property
    def camera(self):
        return CameraSpec().with_resolution(self.resolution)

    data_kind = "labelled"

    def fingerprint(self) -> dict:
        """The frame modules' fingerprint (a labelled folder has no robot file behind it): joints from joints.csv."""
        return {"data": self.data_kind, "joints": int(self.labelled.q.shape[1]),
                "camera": camera_fingerprint(self.camera)}

    @property
    def workspace_radius(self) -> float:
        return float(WORKSPACE_RADIUS)

    def setup(self, stage: str | None = None) -> None:
        if self.renders:
            return
        frames, masks = _resize(self.labelled.frames, self.labelled.masks, self.resolution)
        ids = self.labelled.recordings
        for split, idx in self.split_indices.items():
            self.renders[split] = RenderSet(
                q=self.labelled.q[idx], rgb=frames[idx], robot_mask=masks[idx], geometry_mask=masks[idx],
                ee=self._end_effectors(self.labelled.q[idx]), recording=None if ids is None else ids[idx],
            )

    def _end_effectors(self, q: np.ndarray) -> np.ndarray:
        """(N, 3) the robot's end-effector at each pose with ``data.robot``, else NaN (not known)."""
        if not self.scored_robot:
            return np.full((len(q), 3), np.nan, np.float32)
        return np.array([self.simulator.end_effector(x) for x in q], np.float32).reshape(len(q), 3)

    def dataset(self, split: str, motion_cue: bool | None = None):
        if self.counts.get(split, 0) == 0:
            raise ValueError(f"data=labelled ({self.path}) has no {split} frames: it is a held-out test set "
                             "(score on it with evaluate.py), or set data.fractions=[train,val,test]")
        return super().dataset(split, motion_cue)

    def family_loaders(self) -> dict[str, DataLoader]:
        """One test loader per family, in order of first appearance (empty without ``families.csv``)."""
        if self.families is None:
            return {}
        ds = self.dataset("test")
        out = {}
        for fam in dict.fromkeys(self.families):
            idx = [k for k, f in enumerate(self.families) if f == fam]
            out[fam] = DataLoader(Subset(ds, idx), batch_size=self.eval_batch_size)
        return out


__all__ = ["LABELLED_SPLIT_STREAM", "LabelledDataModule", "LabelledSet", "read_labelled", "read_mask", "write_labelled"]


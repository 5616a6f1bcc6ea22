"""What every data module of the arm's frames shares: :class:`FrameDataModule`, and :class:`FileFrameModule` for
frames read from a file.

Why: simulated renders (:mod:`selfmodel.data.sim`), a recording of the real arm (:mod:`selfmodel.data.recorded`)
and a SelfSimRobot file (:mod:`selfmodel.data.npz`) differ only in where the clean frames, masks and angles come
from. Everything after that is one pipeline, kept here once: the settings every module takes, checked with the
same one-line errors (``data.resolution``, ``data.batch_size``, ``data.n_train``, ...); the clean frames of each
split held as a :class:`~selfmodel.data.cache.RenderSet`; the same :class:`CompositedDataset` compositing
backgrounds and corruptions per sample from the seed, and the same :class:`EpochSampler` and loaders. A subclass
fills ``self.renders`` in ``setup`` and says what its camera and arm are.

Frames read from a file share more (:class:`FileFrameModule`): the split is a permutation of the file's frames
drawn from the seed (each format keeps its own stream, so its splits do not move), the workspace radius is given
in metres or derived from the data, the robot mask is also the mask a new background must not cover, and there
is no simulator or kinematics behind the frames.

The shared settings are declared once, in :class:`FrameSettings`: a subclass names its own parameters and takes
``**settings: Unpack[FrameSettings]``, which the config check (:mod:`selfmodel.config.values`) reads as
parameters too, so every ``data.*`` key is still checked by name and type.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import fields
from typing import Any, Literal, TypedDict, Unpack

import numpy as np
import torch
from torch.utils.data import DataLoader

from selfmodel.background.plate import recording_plates
from selfmodel.data.cache import RenderSet
from selfmodel.data.dataset import CompositedDataset, EpochSampler
from selfmodel.data.seeding import sample_seed

SPLIT_NAMES = ("train", "val", "test")
PLATE_EXCLUSION_PX = 2  # the arm's pixels, dilated by this, are left out of the training plates
PLATE_MASK_STREAM = 11  # the rough first passes of the training plates


def first_pass_like(arm: torch.Tensor, seed: int) -> torch.Tensor:
    """What a rough first segmentation pass calls arm, made from the true arm (N, 1, H, W) in {0, 1}: a fifth of
    it missed in blocks, dilated by 1 to 4 px, and a false blob in every frame; (N, 1, H, W) bool. The plates
    left out where it says arm teach the segmenter the plates its own first pass makes."""
    g = torch.Generator().manual_seed(seed % 2**63)
    n, _, h, w = arm.shape
    keep = torch.nn.functional.interpolate((torch.rand(n, 1, (h + 3) // 4, (w + 3) // 4, generator=g) > 0.2).float(),
                                           size=(h, w), mode="nearest")
    out = torch.empty(n, 1, h, w, dtype=torch.bool)
    yy, xx = torch.meshgrid(torch.arange(h), torch.arange(w), indexing="ij")
    for k in range(n):
        d = int(torch.randint(1, 5, (1,), generator=g))
        grown = torch.nn.functional.max_pool2d((arm[k : k + 1] * keep[k : k + 1]), 2 * d + 1, stride=1, padding=d)
        cy, cx = torch.rand(2, generator=g) * torch.tensor([h, w])
        blob = ((yy - cy) ** 2 + (xx - cx) ** 2 < float(torch.rand(1, generator=g)) * 30 + 4)[None, None]
        out[k] = (grown > 0.5) | blob
    return out


class FrameSettings(TypedDict, total=False):
    """The settings every frame data module takes (their defaults: :class:`FrameDataModule`).

    seed: seeds the split and every per-sample random stream. background, noise: instantiated ``background``
    and ``noise`` configs (None: the frames' own background, clean). batch_size: frames per training step;
    eval_batch_size: per scoring step. num_workers: loader processes. val_subset: validation during training
    uses the first ``val_subset`` val frames (all at the end). motion_cue: add a ``reference`` frame to every
    sample. progress: show a progress bar while frames are made. fresh_each_epoch: True: every training epoch
    draws new backgrounds and corruptions; False: a fixed set of frames (each corrupted once, as in FFKSM's and
    the paper's datasets), made once and kept in memory. recording_cue: add every frame's background plate
    (``plate``, ``plate_support``: :mod:`selfmodel.background.plate`) from the other frames of its recording
    (frames without a recording get an empty plate, support 0); plate_window: the frames a plate is taken from.
    """

    seed: int
    background: Any
    noise: Any
    batch_size: int
    eval_batch_size: int
    num_workers: int
    val_subset: int | None
    motion_cue: bool
    progress: bool
    fresh_each_epoch: bool
    recording_cue: bool
    plate_window: int


def check_count(name: str, value: int, minimum: int) -> int:
    """``value`` when it is an integer >= ``minimum``; else a ValueError naming ``data.<name>``."""
    if not isinstance(value, int) or isinstance(value, bool) or value < minimum:
        raise ValueError(f"data.{name} must be an integer >= {minimum}, got {value!r}")
    return value


def check_radius(radius: float | None) -> float | None:
    """A given workspace radius (metres) when it is > 0; None (derive it) passes."""
    if radius is not None and radius <= 0:
        raise ValueError(f"data.workspace_radius must be > 0 metres, got {radius}")
    return radius


def split_counts(
    n: int, counts: tuple[int, int, int], fractions: tuple[float, float, float] | None
) -> list[int]:
    """Frames per split (train, val, test) of a file of ``n`` frames: ``counts``, scaled down proportionally when
    the file holds fewer, or ``fractions`` of it; every split gets at least one."""
    if n < 3:
        raise ValueError(f"a recording needs at least 3 frames to split into train/val/test, it has {n}")
    if fractions is not None:
        if len(fractions) != 3 or any(f < 0 for f in fractions) or not 0 < sum(fractions) <= 1 + 1e-9:
            raise ValueError(f"data.fractions = {list(fractions)}; need 3 values >= 0 summing to <= 1")
        want = [int(np.floor(f * n)) for f in fractions]
    elif sum(counts) <= n:
        return list(counts)
    else:
        want = [int(np.floor(c * n / sum(counts))) for c in counts]
    val, test = max(1, want[1]), max(1, want[2])
    train = max(1, min(want[0], n - val - test)) if fractions is not None else n - val - test
    return [train, val, test]


def permuted_splits(n: int, counts: dict[str, int], seed: int, stream: int) -> dict[str, np.ndarray]:
    """Sorted frame indices of each split: consecutive runs of ``counts`` frames of a permutation of ``n`` drawn
    from (``seed``, ``stream``). The same seed gives the same split on every machine."""
    g = torch.Generator().manual_seed(sample_seed(seed, "train", 0, stream=stream))
    order = torch.randperm(n, generator=g).numpy()
    out, start = {}, 0
    for split in SPLIT_NAMES:
        out[split] = np.sort(order[start : start + counts[split]])
        start += counts[split]
    return out


def rounded(value: Any, digits: int = 6) -> Any:
    """Floats (also inside lists and tuples) rounded to ``digits`` decimals, tuples as lists: plain values that
    compare equal across machines."""
    if isinstance(value, (list, tuple)):
        return [rounded(v, digits) for v in value]
    if isinstance(value, float):
        return round(value, digits) + 0.0  # no -0.0
    return value


def camera_fingerprint(camera) -> dict:
    """A camera (``sim.camera.CameraSpec``) as plain numbers, rounded to 1e-6: intrinsics, image size, pose,
    distortion and depth range (what a self-model's rays are cast from)."""
    return {f.name: rounded(getattr(camera, f.name)) for f in fields(camera)}


class FrameDataModule:
    """The dataset and loaders over ``self.renders`` (split name -> clean :class:`RenderSet`).

    Args:
        resolution: square image side in pixels (>= 8).
        counts: frames per split asked for (``data.n_train`` / ``n_val`` / ``n_test``, each >= 1); None: the
            subclass decides them.
        seed, background, noise, batch_size, eval_batch_size, num_workers, val_subset, motion_cue, progress,
        fresh_each_epoch: :class:`FrameSettings`.

    A subclass fills ``self.renders`` in ``setup`` (called again by every loader: it returns at once when done),
    and names its kind of data in ``data_kind`` (part of :meth:`fingerprint`).
    """

    data_kind = "frames"

    def __init__(
        self,
        resolution: int,
        counts: dict[str, int] | None = None,
        seed: int = 0,
        background=None,
        noise=None,
        batch_size: int = 32,
        eval_batch_size: int = 64,
        num_workers: int = 0,
        val_subset: int | None = 64,
        motion_cue: bool = False,
        progress: bool = True,
        fresh_each_epoch: bool = True,
        recording_cue: bool = False,
        plate_window: int = 24,
    ) -> None:
        check_count("resolution", resolution, 8)
        check_count("plate_window", plate_window, 1)
        for split, value in (counts or {}).items():
            check_count(f"n_{split}", value, 1)
        check_count("batch_size", batch_size, 1)
        self.resolution, self.seed = resolution, seed
        self.counts: dict[str, int] = dict(counts or {})
        self.background, self.noise = background, noise
        self.batch_size, self.eval_batch_size, self.num_workers = batch_size, eval_batch_size, num_workers
        self.val_subset, self.motion_cue, self.progress = val_subset, motion_cue, progress
        self.fresh_each_epoch = fresh_each_epoch
        self.recording_cue, self.plate_window = bool(recording_cue), int(plate_window)
        self._datasets: dict[str, CompositedDataset] = {}
        self._plates: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
        self.renders: dict[str, RenderSet] = {}

    def fingerprint(self) -> dict:
        """What a self-model trained on these frames is bound to, as plain values (stored in its checkpoint and
        compared with the data it is later scored on, ``selfmodel.training.checkpoints.check_same_data``): the
        kind of data, the joints (their count; names where the data knows them) and the camera. Made without
        rendering or reading a frame."""
        return {"data": self.data_kind, "joints": int(self.n_joints), "camera": camera_fingerprint(self.camera)}

    @property
    def renders_scenes(self) -> bool:
        """True when the background renders whole scenes (``background=scene``) instead of being pasted."""
        return bool(getattr(self.background, "renders_scenes", False))

    def prepare_data(self) -> None:
        self.setup()

    def dataset(self, split: str, motion_cue: bool | None = None) -> CompositedDataset:
        """The split's dataset; with ``fresh_each_epoch=False`` one instance per split, so its kept frames
        serve every loader (training, then scoring)."""
        self.setup()
        motion_cue = self.motion_cue if motion_cue is None else motion_cue
        key = f"{split}/{motion_cue}"
        if key in self._datasets:
            return self._datasets[key]
        ds = CompositedDataset(
            self.renders[split],
            split,
            self.seed,
            background=self._pasted_background(),
            noise=self.noise,
            motion_cue=motion_cue,
            fresh_each_epoch=self.fresh_each_epoch,
            paste=self._paste(split),
            plates=self.plates(split) if self.recording_cue else None,
            random_plate=split == "train",
        )
        if not self.fresh_each_epoch:
            self._datasets[key] = ds
        return ds

    def recordings(self, split: str) -> np.ndarray | None:
        """(N,) recording id of every frame of ``split`` (frames of one recording in time order), or None."""
        self.setup()
        return self.renders[split].recording

    def plates(self, split: str) -> list[tuple[np.ndarray, np.ndarray]]:
        """The split's background plates for the recording cue, three versions: taken where the arm is not (its
        visible pixels dilated by :data:`PLATE_EXCLUSION_PX`: a good first pass), where a rough first pass says
        it is not (:func:`first_pass_like`) and over every pixel (arm included: no first pass); uint8
        ``(plate (N, H, W, 3), support (N, H, W))``. Made once per split."""
        if split in self._plates:
            return self._plates[split]
        r = self.renders[split]
        n, h, w = r.rgb.shape[:3]
        if r.recording is None:
            empty = (np.zeros_like(r.rgb), np.zeros((n, h, w), np.uint8))
            self._plates[split] = [empty]
            return self._plates[split]
        frames = torch.from_numpy(np.ascontiguousarray(r.rgb)).permute(0, 3, 1, 2).float() / 255.0
        ids = torch.from_numpy(np.ascontiguousarray(r.recording)).long()
        arm = torch.from_numpy(np.ascontiguousarray(r.robot_mask))[:, None].float()
        k = 2 * PLATE_EXCLUSION_PX + 1
        exclude = torch.nn.functional.max_pool2d(arm, k, stride=1, padding=PLATE_EXCLUSION_PX) > 0.5
        out = []
        for mask in (exclude, first_pass_like(arm, sample_seed(self.seed, split, 0, stream=PLATE_MASK_STREAM)), None):
            plate, support = recording_plates(frames, ids, mask, self.plate_window)
            out.append(((plate.permute(0, 2, 3, 1) * 255).round().to(torch.uint8).numpy(),
                        (support[:, 0] * 255).round().to(torch.uint8).numpy()))
        self._plates[split] = out
        return out

    def _pasted_background(self):
        """What the dataset pastes behind the arm: the background, or for scenes (whose backgrounds are in the
        renders) their composite share's background when it is drawn fresh per sample (None otherwise)."""
        if not self.renders_scenes:
            return self.background
        return self.background.composite if getattr(self.background, "composite_fresh", False) else None

    def _paste(self, split: str) -> np.ndarray | None:
        """Which frames get :meth:`_pasted_background` (None: all): for scenes, the composited ones only."""
        if not (self.renders_scenes and getattr(self.background, "composite_fresh", False)):
            return None
        return self.background.composite_frames(self.seed, split, len(self.renders[split]))

    def _loader(self, dataset, batch_size: int, shuffle: bool, limit: int | None = None) -> DataLoader:
        n = len(dataset) if limit is None else min(limit, len(dataset))
        return DataLoader(
            dataset,
            batch_size=batch_size,
            sampler=EpochSampler(n, shuffle=shuffle, seed=self.seed),
            num_workers=self.num_workers,
            drop_last=shuffle and len(dataset) >= batch_size,
        )

    def split_truth(
        self, split: str, mask: Literal["visible", "body"] = "visible"
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """What the split's samples hold besides images, straight from its renders (no frame is made):
        joint angles (N, J), true robot masks (N, 1, H, W) in {0, 1} and end-effector positions (N, 3), float32
        as in the loader's batches. ``mask``: ``visible`` (the links' visible pixels, the batches' ``mask``) or
        ``body`` (their whole silhouette, whatever covers them: :meth:`RenderSet.body`)."""
        if mask not in ("visible", "body"):
            raise ValueError(f"mask must be 'visible' or 'body', got {mask!r}")
        self.setup()
        r = self.renders[split]
        m = r.robot_mask if mask == "visible" else r.body()
        return (torch.from_numpy(np.ascontiguousarray(r.q)).float(),
                torch.from_numpy(np.ascontiguousarray(m))[:, None].float(),
                torch.from_numpy(np.ascontiguousarray(r.ee)).float())

    def has_occlusion(self, split: str) -> bool:
        """Whether the split's frames may hide part of the links (its renders hold a separate body mask)."""
        self.setup()
        return self.renders[split].body_mask is not None

    def loader(self, split: str, batch_size: int | None = None, shuffle: bool = False) -> DataLoader:
        """A loader over a whole split in a fixed order (epoch 0), e.g. for scoring."""
        return self._loader(self.dataset(split), batch_size or self.eval_batch_size, shuffle)

    def train_dataloader(self) -> DataLoader:
        return self._loader(self.dataset("train"), self.batch_size, shuffle=True)

    def val_dataloader(self) -> DataLoader:
        return self._loader(self.dataset("val"), self.eval_batch_size, shuffle=False, limit=self.val_subset)

    def test_dataloader(self) -> DataLoader:
        return self._loader(self.dataset("test"), self.eval_batch_size, shuffle=False)


class FileFrameModule(FrameDataModule, ABC):
    """Frames, masks and angles read from a file, split by a permutation drawn from the seed.

    A subclass sets ``split_stream`` (its split's random stream) and ``no_simulator`` (why it has none), sets
    ``self.counts`` (:func:`split_counts`) and ``self.given_radius`` (:func:`check_radius`) in its constructor,
    and implements :meth:`frame_count`, :meth:`read_frames` and :meth:`derived_workspace_radius`
    (where frames and masks come from).
    """

    split_stream: int
    no_simulator: str

    def __init__(self, resolution: int, counts: dict[str, int] | None = None,
                 **settings: Unpack[FrameSettings]) -> None:
        super().__init__(resolution, counts, **settings)
        self.given_radius: float | None = None
        self.split_indices: dict[str, np.ndarray] = {}

    @property
    def simulator(self):
        raise AttributeError(self.no_simulator)

    def virtual_frame(self):
        """Unknown: a file carries no kinematics (the self-model checks the joint convention on the data)."""
        return None

    @property
    def workspace_radius(self) -> float:
        """Metres around the origin (the shoulder) that hold what moves: the given radius, else derived."""
        if self.given_radius is None:
            self.given_radius = self.derived_workspace_radius()
        return float(self.given_radius)

    @abstractmethod
    def derived_workspace_radius(self) -> float:
        """The radius (metres) when none is given."""

    @abstractmethod
    def frame_count(self) -> int:
        """How many frames the file holds."""

    @abstractmethod
    def read_frames(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every frame of the file in its order: q (N, n_joints) float32 radians, rgb (N, R, R, 3) uint8 at
        ``resolution``, robot mask (N, R, R) bool."""

    def setup(self, stage: str | None = None) -> None:
        if self.renders:
            return
        self.split_indices = permuted_splits(self.frame_count(), self.counts, self.seed, self.split_stream)
        q, rgb, robot = self.read_frames()
        recording = self.recording_ids()
        for split, idx in self.split_indices.items():
            self.renders[split] = RenderSet(
                q=q[idx], rgb=rgb[idx], robot_mask=robot[idx],
                geometry_mask=robot[idx],  # what a new background must not cover: the robot itself
                ee=np.full((len(idx), 3), np.nan, np.float32),  # no end-effector position in a file
                recording=None if recording is None else recording[idx],
            )

    def recording_ids(self) -> np.ndarray | None:
        """(N,) the recording of every frame of the file, in its order (None: the frames are not a recording)."""
        return None

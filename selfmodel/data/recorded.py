"""A recording of the arm (``hardware.record``) as a LightningDataModule: ``data=recorded data.path=DIR``.

It yields the same sample dict, through the same dataset and sampler, as :class:`SimDataModule`, so noise,
background, denoising, segmentation and the self-model run on recorded frames unchanged. What differs:

- ``mask`` has no simulator ground truth behind it: it is FFKSM's colour-threshold mask
  (:func:`selfmodel.segment.color.color_threshold_mask`) of the clean recorded frame, which is what FFKSM
  trains on with its real arm. It is only as good as the white wall behind the arm.
- ``ee`` is unknown: NaN.
- ``q`` is the *measured* angle (present position), not the commanded goal.
- The camera is FFKSM's (``data.camera=null``) or a calibrated one (``data.camera=PATH``, a camera YAML from
  ``hardware``'s calibration): frames are then undistorted on load and mapped to the square image of
  ``data.resolution`` like the camera itself (:mod:`selfmodel.data.frames`), and the self-model casts that
  pinhole's rays.
- A new background needs to know which pixels are the arm, so compositing is allowed only for recordings made
  in front of a white wall (manifest ``white_wall: true``): the colour-threshold mask is the foreground and
  everything else (wall, white base, shadows) is replaced.

The split is a permutation of the frames drawn from the seed: ``n_train / n_val / n_test`` frames
(8,000 / 2,000 / 2,000: the paper's 10,000 training and 2,000 test images), scaled down proportionally when
the recording is smaller, or given directly as ``fractions``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from hardware.recording import read_recording
from selfmodel.data.cache import RenderSet
from selfmodel.data.frames import calibrated_frames, resize_square
from selfmodel.data.seeding import sample_seed
from selfmodel.data.sim import SPLIT_NAMES, SimDataModule
from selfmodel.segment.color import color_threshold_mask
from sim.arm import WORKSPACE_RADIUS
from sim.camera import CameraSpec

SPLIT_STREAM = 97


def split_counts(
    n: int, counts: tuple[int, int, int], fractions: tuple[float, float, float] | None
) -> list[int]:
    """Frames per split (train, val, test) for a recording of ``n`` frames; every split gets at least one."""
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


class RecordedDataModule(SimDataModule):
    """Frames of a recording made with ``python -m hardware.record``.

    Args:
        path: the recording folder (mandatory).
        resolution: square side of the frames it yields; recorded frames are resized if they differ.
        n_train, n_val, n_test: frames per split; scaled proportionally when the recording is smaller.
        fractions: (train, val, test) shares of the recording instead of counts.
        mask_threshold: colour-threshold level for the ``mask`` key (a pixel is robot when every channel is
            below it).
        camera: the camera YAML of the camera that took the frames (``selfmodel-camera/1``, see
            ``sim.camera_file``): frames are undistorted and mapped to the square image, and the self-model
            casts its rays from it; None: FFKSM's camera (1 m in front of the shoulder, vertical FOV 42°),
            which is also the simulated recordings' camera.
        workspace_radius: radius (m) of a sphere around the shoulder holding the arm; None: the simulated
            arm's (``sim.arm.WORKSPACE_RADIUS``), right for an arm printed to the same dimensions.
        seed, background, noise, batch_size, eval_batch_size, num_workers, val_subset, motion_cue, progress,
        fresh_each_epoch: as for :class:`SimDataModule`.
    """

    def __init__(
        self,
        path: str,
        resolution: int = 100,
        n_train: int = 8000,
        n_val: int = 2000,
        n_test: int = 2000,
        fractions: tuple[float, float, float] | None = None,
        seed: int = 0,
        background=None,
        noise=None,
        batch_size: int = 32,
        eval_batch_size: int = 64,
        num_workers: int = 0,
        val_subset: int | None = 64,
        motion_cue: bool = False,
        progress: bool = True,
        mask_threshold: float = 0.35,
        camera: str | None = None,
        workspace_radius: float | None = None,
        fresh_each_epoch: bool = True,
    ) -> None:
        super().__init__(
            variant="intact", resolution=resolution, n_train=n_train, n_val=n_val, n_test=n_test, seed=seed,
            cache_dir=None, background=background, noise=noise, batch_size=batch_size,
            eval_batch_size=eval_batch_size, num_workers=num_workers, val_subset=val_subset,
            motion_cue=motion_cue, progress=progress, fresh_each_epoch=fresh_each_epoch, camera=camera,
        )
        if not 0.0 < mask_threshold < 1.0:
            raise ValueError(f"data.mask_threshold must be in (0, 1), got {mask_threshold}")
        self.path = Path(path)
        self.recording = read_recording(self.path)  # validates now: a bad path fails before training starts
        manifest = self.recording.manifest
        if background is not None and not manifest.get("white_wall", False):
            raise ValueError(
                f"background compositing needs a recording in front of a white wall; "
                f"{self.path}/manifest.json has white_wall: false (use background=null)"
            )
        self.requested = (n_train, n_val, n_test)
        self.fractions = None if fractions is None else tuple(float(f) for f in fractions)
        self.counts = dict(zip(SPLIT_NAMES, split_counts(len(self.recording), self.requested, self.fractions),
                               strict=True))
        self.mask_threshold = mask_threshold
        self._check_camera_crop(manifest)
        if workspace_radius is not None and workspace_radius <= 0:
            raise ValueError(f"data.workspace_radius must be > 0 metres, got {workspace_radius}")
        self._workspace_radius = workspace_radius
        self.split_indices: dict[str, np.ndarray] = {}

    @property
    def simulator(self):
        raise AttributeError("a recording has no simulator: no ground-truth masks, surface points or EE")

    @property
    def n_joints(self) -> int:
        return int(self.recording.q.shape[1])

    @property
    def static_in_mask(self) -> bool:
        """Whether the masks hold the arm's static base: the manifest's ``base_in_mask`` (``record.base_in_mask``
        of ``hardware.record``); absent (older recordings): False, the colour threshold leaves out a white base."""
        return bool(self.recording.manifest.get("base_in_mask", False))

    def virtual_frame(self):
        """Unknown: a recording carries no kinematics (the self-model checks the convention on the data)."""
        return None

    @property
    def camera(self) -> CameraSpec:
        """The pinhole of the frames as this module yields them (undistorted, square, ``resolution`` px)."""
        return (self.camera_spec or CameraSpec()).undistorted().with_resolution(self.resolution)

    def _check_camera_crop(self, manifest: dict) -> None:
        """Square frames of a non-square calibrated camera must be its centred square, not a stretch."""
        cam, info = self.camera_spec, manifest.get("camera")
        if cam is None or cam.width == cam.height or not isinstance(info, dict) or info.get("crop", True):
            return
        raise ValueError(
            f"data.camera: {self.path}/manifest.json was recorded with camera.crop=false (the {cam.width}x"
            f"{cam.height} image stretched to a square), which a calibrated pinhole cannot describe; record with "
            "camera.crop=true"
        )

    def _frames(self) -> np.ndarray:
        """Every recorded frame as a square RGB image of ``camera``, undistorted when the camera has a YAML."""
        frames = self.recording.load_frames()
        if self.camera_spec is None:
            return resize_square(frames, self.resolution)
        try:
            return calibrated_frames(frames, self.camera_spec, self.resolution)
        except ValueError as err:
            raise ValueError(f"data.camera: {self.path}: {err}") from None

    @property
    def workspace_radius(self) -> float:
        """Metres around the shoulder that hold the whole arm (the self-model samples rays inside it)."""
        if self._workspace_radius is not None:
            return float(self._workspace_radius)
        return float(WORKSPACE_RADIUS)

    def render_spec(self, split: str) -> dict:
        return {"recording": str(self.path), "resolution": self.resolution, "seed": self.seed, "split": split,
                "count": self.counts[split], "mask_threshold": self.mask_threshold}

    def _split(self) -> dict[str, np.ndarray]:
        g = torch.Generator().manual_seed(sample_seed(self.seed, "train", 0, stream=SPLIT_STREAM))
        order = torch.randperm(len(self.recording), generator=g).numpy()
        out, start = {}, 0
        for split in SPLIT_NAMES:
            out[split] = np.sort(order[start : start + self.counts[split]])
            start += self.counts[split]
        return out

    def setup(self, stage: str | None = None) -> None:
        if self.renders:
            return
        self.split_indices = self._split()
        rgb = self._frames()
        x = torch.from_numpy(rgb).permute(0, 3, 1, 2).float() / 255.0
        robot = color_threshold_mask(x, self.mask_threshold)[:, 0].bool().numpy()
        for split, idx in self.split_indices.items():
            self.renders[split] = RenderSet(
                q=self.recording.q[idx].astype(np.float32),
                rgb=rgb[idx],
                robot_mask=robot[idx],
                geometry_mask=robot[idx],  # what a new background must not cover: the dark links
                ee=np.full((len(idx), 3), np.nan, np.float32),
            )

"""A recording of the arm (``hardware.record``) as a data module: ``data=recorded data.path=DIR``.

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
from typing import Unpack

import numpy as np
import torch

from hardware.recording import read_recording
from selfmodel.data.frame_module import (
    SPLIT_NAMES,
    FileFrameModule,
    FrameSettings,
    check_radius,
    split_counts,
)
from selfmodel.data.frames import calibrated_frames, resize_square
from selfmodel.segment.color import color_threshold_mask
from sim.arm import WORKSPACE_RADIUS
from sim.camera import CameraSpec
from sim.camera_file import camera_from_config

SPLIT_STREAM = 97
__all__ = ["SPLIT_STREAM", "RecordedDataModule", "split_counts"]  # split_counts: where callers found it


class RecordedDataModule(FileFrameModule):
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
        settings: seed, batch sizes, background, noise, ...: :class:`~selfmodel.data.frame_module.FrameSettings`.
    """

    split_stream = SPLIT_STREAM
    data_kind = "recorded"
    no_simulator = "a recording has no simulator: no ground-truth masks, surface points or EE"

    def __init__(
        self,
        path: str,
        resolution: int = 100,
        n_train: int = 8000,
        n_val: int = 2000,
        n_test: int = 2000,
        fractions: tuple[float, float, float] | None = None,
        mask_threshold: float = 0.35,
        camera: str | None = None,
        workspace_radius: float | None = None,
        **settings: Unpack[FrameSettings],
    ) -> None:
        super().__init__(resolution, {"train": n_train, "val": n_val, "test": n_test}, **settings)
        self.camera_spec = camera_from_config(camera, "data.camera")  # None: FFKSM's camera
        if not 0.0 < mask_threshold < 1.0:
            raise ValueError(f"data.mask_threshold must be in (0, 1), got {mask_threshold}")
        self.path = Path(path)
        self.recording = read_recording(self.path)  # validates now: a bad path fails before training starts
        manifest = self.recording.manifest
        if self.background is not None and not manifest.get("white_wall", False):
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
        self.given_radius = check_radius(workspace_radius)

    @property
    def n_joints(self) -> int:
        return int(self.recording.q.shape[1])

    @property
    def static_in_mask(self) -> bool:
        """Whether the masks hold the arm's static base: the manifest's ``base_in_mask`` (``record.base_in_mask``
        of ``hardware.record``); absent (older recordings): False, the colour threshold leaves out a white base."""
        return bool(self.recording.manifest.get("base_in_mask", False))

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

    def derived_workspace_radius(self) -> float:
        """The simulated arm's (``sim.arm.WORKSPACE_RADIUS``): an arm printed to the same dimensions."""
        return float(WORKSPACE_RADIUS)

    def render_spec(self, split: str) -> dict:
        return {"recording": str(self.path), "resolution": self.resolution, "seed": self.seed, "split": split,
                "count": self.counts[split], "mask_threshold": self.mask_threshold}

    def frame_count(self) -> int:
        return len(self.recording)

    def recording_ids(self) -> np.ndarray:
        """One recording: every frame of one room from one camera, in time order."""
        return np.zeros(len(self.recording), np.int32)

    def read_frames(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The recorded angles, frames and their colour-threshold masks (the dark links)."""
        rgb = self._frames()
        x = torch.from_numpy(rgb).permute(0, 3, 1, 2).float() / 255.0
        robot = color_threshold_mask(x, self.mask_threshold)[:, 0].bool().numpy()
        return self.recording.q.astype(np.float32), rgb, robot

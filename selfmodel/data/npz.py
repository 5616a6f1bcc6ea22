"""SelfSimRobot's (FFKSM's) data set format as a data module: ``data=npz data.path=FILE.npz``.

Why: researchers who ran FFKSM's public code hold their images and angles in one ``.npz``; this reads it into
the same sample dict as simulated and recorded frames, so noise, backgrounds, denoisers, segmenters, the
self-model and every metric run on it unchanged, and :mod:`selfmodel.data.export_npz` writes any project data
set back out in it, so results compare with FFKSM's own training code.

The format (docs/robots.md):

- ``images`` (N, H, W) float in [0, 1], square, the robot = 1 on 0 (FFKSM inverts its renders; a base in view
  is in the image). The mask *is* the image (>= 0.5), no colour threshold; the frame the pipeline sees is its
  inverse, a black robot on white, as in FFKSM's camera images.
- ``angles`` (N, DOF) in degrees, 1 to 7 joints.
- ``focal`` in pixels of the square image: FFKSM's camera on +x at 1 m looking at the origin, z up.
- ``poses`` (optional): (4, 4) or (N, 4, 4) camera-to-world of that one camera in NeRF's (OpenGL) convention.

The split is a permutation of the frames drawn from the seed: ``fractions`` (train, val, test), default
78 / 2 / 20 %: FFKSM's 80/20 train/test, with 2 % of its training share kept for the validation monitor.

Example:
    >>> dm = NpzDataModule("robot.npz")  # doctest: +SKIP
    >>> dm.setup(); dm.n_joints  # doctest: +SKIP
    4
"""

from __future__ import annotations

import io
import math
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Unpack

import cv2
import numpy as np

from selfmodel.base.atomic import atomic_write_bytes
from selfmodel.data.frame_module import SPLIT_NAMES, FileFrameModule, FrameSettings, check_radius, split_counts
from sim.camera import CameraSpec

SPLIT_STREAM = 96
REQUIRED_KEYS = ("images", "angles", "focal")
FFKSM_DISTANCE = 1.0  # metres from the camera to the origin


@dataclass
class NpzData:
    """The arrays of one SelfSimRobot file.

    images: (N, H, W) float32 in [0, 1], robot = 1. angles: (N, DOF) float64 degrees. focal: pixels.
    poses: None, (4, 4) or (N, 4, 4) float64 camera-to-world.
    """

    images: np.ndarray
    angles: np.ndarray
    focal: float
    poses: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.images)


def read_npz(path: str | Path) -> NpzData:
    """Read and check a SelfSimRobot ``.npz``.

    Raises:
        FileNotFoundError / ValueError: one line naming the file and the key at fault (missing key, NaN
        angles, images outside [0, 1], mismatched counts, non-square images, bad focal or poses).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"data.path={path}: no such file (a SelfSimRobot .npz)")
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile) as err:
        raise ValueError(f"data.path={path} is not a readable .npz ({err})") from None
    for key in REQUIRED_KEYS:
        if key not in arrays:
            raise ValueError(f"data.path={path} has no key {key!r}; a SelfSimRobot file holds "
                             f"{', '.join(REQUIRED_KEYS)} (and optionally poses); it has {', '.join(arrays) or 'none'}")
    images = np.asarray(arrays["images"])
    angles = np.asarray(arrays["angles"])
    if images.ndim != 3 or images.shape[1] != images.shape[2] or images.shape[1] < 8:
        raise ValueError(f"{path}: images must be (N, H, W) with square frames H = W >= 8, got shape {images.shape}")
    if not np.issubdtype(images.dtype, np.number) or images.dtype == np.bool_:
        images = images.astype(np.float32)
    images = images.astype(np.float32, copy=False)
    if not np.isfinite(images).all() or images.min() < 0.0 or images.max() > 1.0:
        bad = int(np.flatnonzero(~np.isfinite(images.reshape(len(images), -1)).all(1)
                                 | (images.reshape(len(images), -1).min(1) < 0)
                                 | (images.reshape(len(images), -1).max(1) > 1))[0])
        raise ValueError(f"{path}: images must be floats in [0, 1] (robot = 1 on 0); image {bad} has values in "
                         f"[{np.nanmin(images[bad]):.4g}, {np.nanmax(images[bad]):.4g}]")
    if angles.ndim != 2 or not 1 <= angles.shape[1] <= 7:
        raise ValueError(f"{path}: angles must be (N, DOF) degrees with 1 to 7 joints, got shape {angles.shape}")
    if len(angles) != len(images):
        raise ValueError(f"{path}: {len(images)} images but {len(angles)} rows of angles; the counts must match")
    angles = angles.astype(np.float64, copy=False)
    if not np.isfinite(angles).all():
        row = int(np.flatnonzero(~np.isfinite(angles).all(1))[0])
        raise ValueError(f"{path}: angles row {row} is not finite ({angles[row].tolist()}); every angle must be a "
                         "number of degrees")
    focal = np.asarray(arrays["focal"], dtype=np.float64)
    if focal.size != 1 or not np.isfinite(focal).all() or float(focal.reshape(-1)[0]) <= 0:
        raise ValueError(f"{path}: focal must be one positive number of pixels, got {arrays['focal']!r}")
    poses = arrays.get("poses")
    if poses is not None:
        poses = np.asarray(poses, dtype=np.float64)
        if poses.shape not in ((4, 4), (len(images), 4, 4)) or not np.isfinite(poses).all():
            raise ValueError(f"{path}: poses must be a finite (4, 4) or ({len(images)}, 4, 4) camera-to-world, "
                             f"got shape {poses.shape}")
        if poses.ndim == 3 and np.abs(poses - poses[:1]).max() > 1e-6:
            raise ValueError(f"{path}: poses change from frame to frame; one fixed camera is supported")
    return NpzData(images, angles, float(focal.reshape(-1)[0]), poses)


def write_npz(path: str | Path, data: NpzData) -> Path:
    """Write ``data`` as a SelfSimRobot ``.npz`` (atomically: a killed write leaves no partial file)."""
    buf = io.BytesIO()
    extra = {} if data.poses is None else {"poses": np.asarray(data.poses, dtype=np.float64)}
    np.savez(buf, images=np.asarray(data.images, dtype=np.float32), angles=np.asarray(data.angles, np.float64),
             focal=np.asarray(data.focal, dtype=np.float64), **extra)
    return atomic_write_bytes(path, buf.getvalue())


def ffksm_pose(position=(FFKSM_DISTANCE, 0.0, 0.0)) -> np.ndarray:
    """(4, 4) camera-to-world of FFKSM's camera (OpenGL: the camera looks along its -z, y up)."""
    return camera_pose(CameraSpec.look_at(position=tuple(position)))


def camera_pose(camera: CameraSpec) -> np.ndarray:
    """(4, 4) camera-to-world of a ``CameraSpec`` in NeRF's (OpenGL) axes: columns x right, y up, z backward."""
    pose = np.eye(4)
    pose[:3, :3] = camera.gl_rotation()
    pose[:3, 3] = camera.position
    return pose


def camera_from_npz(focal: float, size: int, poses: np.ndarray | None, resolution: int,
                    near: float = 0.6, far: float = 1.4) -> CameraSpec:
    """The ``CameraSpec`` of a SelfSimRobot file: square ``size`` px at ``focal`` px, rendered at
    ``resolution``; placed by ``poses`` (first frame) or FFKSM's (1, 0, 0) looking at the origin."""
    fovy = math.degrees(2.0 * math.atan(0.5 * size / focal))
    if poses is None:
        return CameraSpec.look_at(fovy_deg=fovy, width=resolution, near=near, far=far)
    pose = poses if poses.ndim == 2 else poses[0]
    rot, pos = pose[:3, :3], pose[:3, 3]
    return CameraSpec.look_at(position=tuple(pos), target=tuple(pos - rot[:, 2]), up=tuple(rot[:, 1]),
                              fovy_deg=fovy, width=resolution, near=near, far=far)


def estimate_workspace_radius(masks: np.ndarray, camera: CameraSpec, margin: float = 1.15,
                              static_share: float = 0.95) -> float:
    """Radius (m) of a sphere about the origin that holds what moves in the masks: every robot pixel's ray
    passes within that radius of the origin, so the farthest such ray bounds it from below; ``margin`` widens
    it for depth (a part may lie off the ray's closest point). Pixels on in ``static_share`` of the frames
    (a base: the self-model predicts those directly) are left out. Capped by what near/far allow."""
    seen = (masks.any(0) & (masks.mean(0) < static_share)).reshape(-1)
    dirs = camera.ray_directions().reshape(-1, 3)[seen]
    origin = np.asarray(camera.position)
    if len(dirs) == 0:
        return 0.25
    closest = np.linalg.norm(np.cross(dirs, -origin[None]), axis=1)
    cap = min(np.linalg.norm(origin) - camera.near, camera.far - np.linalg.norm(origin))
    return float(min(cap, max(0.05, margin * closest.max())))


class NpzDataModule(FileFrameModule):
    """Frames of a SelfSimRobot ``.npz`` (see the module docstring).

    Args:
        path: the ``.npz`` file (mandatory).
        resolution: square side of the frames it yields; None: the file's (frames are resized otherwise).
        fractions: (train, val, test) shares of the frames, drawn from the seed (default 0.78 / 0.02 / 0.2).
        workspace_radius: metres about the origin holding the robot; None: estimated from the masks.
        near, far: depth range of the camera's rays, metres (FFKSM: 0.6 and 1.4).
        settings: seed, batch sizes, background, noise, ...: :class:`~selfmodel.data.frame_module.FrameSettings`.
    """

    split_stream = SPLIT_STREAM
    no_simulator = "an npz data set has no simulator: no ground-truth surface points or end-effector"

    def __init__(
        self,
        path: str,
        resolution: int | None = None,
        fractions: tuple[float, float, float] = (0.78, 0.02, 0.2),
        workspace_radius: float | None = None,
        near: float = 0.6,
        far: float = 1.4,
        **settings: Unpack[FrameSettings],
    ) -> None:
        self.path = Path(path)
        self.npz = read_npz(self.path)  # validates now: a bad file fails before anything else
        size = self.npz.images.shape[1]
        super().__init__(size if resolution is None else resolution, **settings)
        if not 0 < near < far:
            raise ValueError(f"data.near/data.far must satisfy 0 < near < far, got {near}, {far}")
        self.fractions = tuple(float(f) for f in fractions)
        self.counts = dict(zip(SPLIT_NAMES, split_counts(len(self.npz), (1, 1, 1), self.fractions), strict=True))
        self._cam = camera_from_npz(self.npz.focal, size, self.npz.poses, self.resolution, near, far)
        self.given_radius = check_radius(workspace_radius)

    @property
    def camera(self) -> CameraSpec:
        return self._cam

    @property
    def n_joints(self) -> int:
        return int(self.npz.angles.shape[1])

    @property
    def joint_limits(self) -> np.ndarray:
        """(n_joints, 2) radians: the range the file's angles span."""
        q = np.radians(self.npz.angles)
        return np.stack([q.min(0), q.max(0)], axis=1)

    @property
    def static_in_mask(self) -> bool:
        """FFKSM's images draw the base with the robot."""
        return True

    def derived_workspace_radius(self) -> float:
        return estimate_workspace_radius(self._masks(), self._cam)

    def render_spec(self, split: str) -> dict:
        return {"npz": str(self.path), "resolution": self.resolution, "seed": self.seed, "split": split,
                "count": self.counts[split]}

    def frame_count(self) -> int:
        return len(self.npz)

    def _images(self) -> np.ndarray:
        """(N, R, R) float32 images at the module's resolution (area-resized when smaller)."""
        imgs = self.npz.images
        if imgs.shape[1] == self.resolution:
            return imgs
        interp = cv2.INTER_AREA if imgs.shape[1] > self.resolution else cv2.INTER_LINEAR
        return np.stack([cv2.resize(f, (self.resolution, self.resolution), interpolation=interp) for f in imgs])

    def _masks(self) -> np.ndarray:
        return self._images() >= 0.5

    def read_frames(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The file's images as black robots on white (grey RGB), their masks (>= 0.5) and angles in radians."""
        imgs = self._images()
        gray = np.round((1.0 - imgs) * 255.0).astype(np.uint8)
        rgb = np.repeat(gray[..., None], 3, axis=-1)
        return np.radians(self.npz.angles).astype(np.float32), rgb, imgs >= 0.5

    def export_arrays(self) -> NpzData:
        """The file's frames at this module's resolution, in the file's order (what the exporter writes)."""
        imgs = self._images()
        poses = None if self.npz.poses is None else self.npz.poses
        focal = self.npz.focal * self.resolution / self.npz.images.shape[1]
        return NpzData(imgs, self.npz.angles, focal, poses)

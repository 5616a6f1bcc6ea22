"""SelfSimRobot's (FFKSM's) data set format as a data module: ``data=npz data.path=FILE.npz``.

Why: researchers who ran FFKSM's public code hold their images and angles in one ``.npz``; this reads it into
the same sample dict as simulated and recorded frames, so noise, backgrounds, denoisers, segmenters, the
self-model and every metric run on it unchanged, and :mod:`selfmodel.data.export_npz` writes any project data
set back out in it, so results compare with FFKSM's own training code.

The format (docs/robots.md):

- ``images`` (N, H, W) float in [0, 1], square, the robot = 1 on 0 (FFKSM inverts its renders; a base in view
  is in the image). The mask *is* the image (>= 0.5), no colour threshold; the frame the pipeline sees is its
  inverse, a black robot on white, as in FFKSM's camera images.
- ``angles`` (N, DOF) in degrees, 1 to 7 joints (a file in radians says so: ``data.angle_units=radians``).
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


ANGLE_UNITS = ("degrees", "radians")
MIN_FRAMES = 3  # one frame each for train, val and test


def _numbers(path: Path, key: str, value: np.ndarray, what: str) -> np.ndarray:
    """``value`` as float64 when its dtype holds real numbers (integers or floats); else one line naming it."""
    if value.dtype == np.bool_ or not (np.issubdtype(value.dtype, np.integer) or np.issubdtype(value.dtype,
                                                                                              np.floating)):
        kind = {"U": "strings", "S": "bytes", "b": "booleans", "c": "complex numbers", "O": "objects"}.get(
            value.dtype.kind, f"dtype {value.dtype}")
        raise ValueError(f"{path}: {key} must be numbers ({what}), got {kind} (dtype {value.dtype.str})")
    return value.astype(np.float64, copy=False)


def _load_arrays(path: Path) -> dict[str, np.ndarray]:
    if path.is_dir():
        raise ValueError(f"data.path={path} is a folder, not a file (a SelfSimRobot .npz)")
    if not path.is_file():
        raise FileNotFoundError(f"data.path={path}: no such file (a SelfSimRobot .npz)")
    if path.stat().st_size == 0:
        raise ValueError(f"data.path={path} is empty (0 bytes), not a SelfSimRobot .npz")
    try:
        with np.load(path, allow_pickle=False) as z:
            if not hasattr(z, "files"):  # a bare .npy array, not an archive of named arrays
                raise ValueError("one array, not an archive of named arrays")
            return {k: z[k] for k in z.files}
    except Exception as err:  # noqa: BLE001 - any failure to read (zip, zlib, pickle, EOF) means the same here
        reason = (str(err).strip().splitlines() or [type(err).__name__])[0]
        raise ValueError(f"data.path={path} is not a readable .npz ({type(err).__name__}: {reason})") from None


def _check_angles(path: Path, angles: np.ndarray, units: str) -> np.ndarray:
    """The angles in degrees, refused when they cannot be what ``units`` says (see :func:`read_npz`)."""
    if len(angles) and np.ptp(angles, axis=0).max() == 0:
        raise ValueError(f"{path}: the angles never change (every frame has {angles[0].tolist()}); a self-model "
                         "needs frames of the arm in different poses")
    largest = float(np.abs(angles).max()) if angles.size else 0.0
    if units == "degrees" and largest <= math.pi:
        raise ValueError(f"{path}: every angle is within +-pi (largest |angle| {largest:.3g}), an arm that barely "
                         "moves if these were degrees (a real data set spans tens of degrees): they look like "
                         "radians; if they are, add data.angle_units=radians (the format's unit is degrees)")
    if units == "radians":
        if largest > 2 * math.pi:
            raise ValueError(f"{path}: data.angle_units=radians but the angles reach {largest:.4g}, more than 2 pi: "
                             "they look like degrees (the format's unit); drop data.angle_units=radians")
        return np.degrees(angles)
    return angles


def read_npz(path: str | Path, angle_units: str = "degrees") -> NpzData:
    """Read and check a SelfSimRobot ``.npz``; the angles are returned in degrees whatever ``angle_units``.

    ``angle_units``: what the file's angles are, ``degrees`` (the format's) or ``radians``. Angles that cannot
    be in that unit are refused: all within +-pi "degrees" (an arm that barely moves: radians, surely), or
    "radians" beyond 2 pi.

    Raises:
        FileNotFoundError / ValueError: one line naming the file and what is wrong with it (unreadable or empty,
        a missing key, values that are not numbers, NaN angles, images outside [0, 1], fewer than 3 frames,
        mismatched counts, non-square images, no robot pixel or an image that is not inverted, bad focal or
        poses, angles in another unit than said).
    """
    path = Path(path).expanduser()
    if angle_units not in ANGLE_UNITS:
        raise ValueError(f"data.angle_units must be degrees or radians, got {angle_units!r}")
    arrays = _load_arrays(path)
    for key in REQUIRED_KEYS:
        if key not in arrays:
            raise ValueError(f"data.path={path} has no key {key!r}; a SelfSimRobot file holds "
                             f"{', '.join(REQUIRED_KEYS)} (and optionally poses); it has {', '.join(arrays) or 'none'}")
    images = np.asarray(arrays["images"])
    angles = np.asarray(arrays["angles"])
    if images.ndim != 3 or images.shape[1] != images.shape[2] or images.shape[1] < 8:
        raise ValueError(f"{path}: images must be (N, H, W) with square frames H = W >= 8, got shape {images.shape}")
    if len(images) < MIN_FRAMES:
        raise ValueError(f"{path}: holds {len(images)} frames; a data set needs at least {MIN_FRAMES} (one each "
                         "for train, val and test)")
    if images.dtype != np.bool_:
        images = _numbers(path, "images", images, "floats in [0, 1], robot = 1 on 0")
    images = images.astype(np.float32, copy=False)
    if not np.isfinite(images).all() or images.min() < 0.0 or images.max() > 1.0:
        bad = int(np.flatnonzero(~np.isfinite(images.reshape(len(images), -1)).all(1)
                                 | (images.reshape(len(images), -1).min(1) < 0)
                                 | (images.reshape(len(images), -1).max(1) > 1))[0])
        raise ValueError(f"{path}: images must be floats in [0, 1] (robot = 1 on 0); image {bad} has values in "
                         f"[{np.nanmin(images[bad]):.4g}, {np.nanmax(images[bad]):.4g}]")
    robot_share = float((images >= 0.5).mean())
    if robot_share == 0.0:
        raise ValueError(f"{path}: no robot pixel (>= 0.5) in any image; the format's images are robot = 1 on 0")
    if robot_share > 0.5:
        raise ValueError(f"{path}: {robot_share:.0%} of the pixels are robot (>= 0.5): a dark robot on a light "
                         "background, it seems; the format's images are robot = 1 on 0 (FFKSM inverts its "
                         "renders): write 1 - images")
    if angles.ndim != 2 or not 1 <= angles.shape[1] <= 7:
        raise ValueError(f"{path}: angles must be (N, DOF) degrees with 1 to 7 joints, got shape {angles.shape}")
    if len(angles) != len(images):
        raise ValueError(f"{path}: {len(images)} images but {len(angles)} rows of angles; the counts must match")
    angles = _numbers(path, "angles", angles, "degrees")
    if not np.isfinite(angles).all():
        row = int(np.flatnonzero(~np.isfinite(angles).all(1))[0])
        raise ValueError(f"{path}: angles row {row} is not finite ({angles[row].tolist()}); every angle must be a "
                         "number of degrees")
    angles = _check_angles(path, angles, angle_units)
    focal = np.asarray(arrays["focal"])
    ok = focal.size == 1 and focal.dtype.kind in "iuf" and np.isfinite(focal).all() and float(focal.reshape(-1)[0]) > 0
    if not ok:
        raise ValueError(f"{path}: focal must be one positive number of pixels, got {arrays['focal']!r}")
    focal = focal.astype(np.float64)
    poses = arrays.get("poses")
    if poses is not None:
        poses = np.asarray(poses)
        if poses.dtype.kind not in "iuf" or poses.shape not in ((4, 4), (len(images), 4, 4)) \
                or not np.isfinite(poses.astype(np.float64)).all():
            raise ValueError(f"{path}: poses must be a finite (4, 4) or ({len(images)}, 4, 4) camera-to-world, "
                             f"got shape {poses.shape} ({poses.dtype.str})")
        poses = poses.astype(np.float64)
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
        angle_units: the unit of the file's angles, ``degrees`` (the format's) or ``radians``.
        settings: seed, batch sizes, background, noise, ...: :class:`~selfmodel.data.frame_module.FrameSettings`.
    """

    split_stream = SPLIT_STREAM
    data_kind = "npz"
    no_simulator = "an npz data set has no simulator: no ground-truth surface points or end-effector"

    def __init__(
        self,
        path: str,
        resolution: int | None = None,
        fractions: tuple[float, float, float] = (0.78, 0.02, 0.2),
        workspace_radius: float | None = None,
        near: float = 0.6,
        far: float = 1.4,
        angle_units: str = "degrees",
        **settings: Unpack[FrameSettings],
    ) -> None:
        self.path = Path(path).expanduser()
        self.npz = read_npz(self.path, angle_units)  # validates now: a bad file fails before anything else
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

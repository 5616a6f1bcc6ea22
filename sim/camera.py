"""The project's one camera: a general pinhole (OpenCV convention) that the simulator renders with, the
self-model casts its rays from, and a calibration (``hardware``) describes.

Why one class: the simulator, the self-model and the real camera must agree to the pixel on where a 3-D point
appears, so they share this object instead of converting between look-at parameters and intrinsics.

Conventions (metres, the arm's base frame = the simulator's world frame, +z up):
- ``rotation`` is R_world_from_camera in OpenCV's convention: its columns are the camera's x (image right),
  y (image down) and z (forward, the optical axis) axes in world coordinates, so
  ``p_world = position + rotation @ p_cam``. MuJoCo's cameras look along their -z with +y up
  (:meth:`CameraSpec.gl_rotation` gives that matrix).
- Pixel (row i, column j) has its centre at continuous image coordinates (u, v) = (j + 0.5, i + 0.5), the
  image's top-left corner at (0, 0), so a centred principal point is (width / 2, height / 2). OpenCV and
  the camera YAML count from pixel centres: cx_opencv = cx - 0.5 (:meth:`CameraSpec.opencv_matrix`).
  A camera-frame point (x, y, z), z > 0, projects to u = cx + fx * x / z, v = cy + fy * y / z.
- ``distortion`` is OpenCV's (k1, k2, p1, p2, k3) of the raw sensor image. Rays, renders and projections are
  of the ideal (undistorted) pinhole; recorded frames are undistorted on load (``selfmodel.data.frames``), so
  everything downstream of the camera sees that pinhole. ``project(..., distort=True)`` maps to raw pixels.
- The project's images are square. :meth:`CameraSpec.with_resolution` maps any camera to the square image of
  ``n`` x ``n`` pixels: the centred square of side ``min(width, height)`` (offsets ``(width - side) // 2`` and
  ``(height - side) // 2``) scaled by ``n / side``; a 640x480 camera keeps its central 480x480 pixels, with
  cx' = (cx - 80) * n / 480, cy' = cy * n / 480, fx' = fx * n / 480, fy' = fy * n / 480.

The default, ``CameraSpec()``, is FFKSM's camera: at (1, 0, 0) looking at the origin with +z up, vertical field
of view 42 degrees, 100 x 100 pixels (fx = fy = 130.254 px, cx = cy = 50), rays sampled on [0.6, 1.4] m.

Example:
    >>> cam = CameraSpec()
    >>> uv, depth = cam.project(np.array([[0.0, 0.0, 0.0]]))
    >>> uv.tolist(), depth.tolist()
    ([[50.0, 50.0]], [1.0])
    >>> origins, dirs = cam.rays()  # torch (H*W, 3) float32 each, row-major
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np
import torch

# FFKSM's camera (focal length from the vertical field of view).
FFKSM_FOVY_DEG = 42.0
FFKSM_SIZE = 100
FFKSM_FOCAL = (FFKSM_SIZE / 2.0) / math.tan(math.radians(FFKSM_FOVY_DEG) / 2.0)
# OpenCV axes of a camera at +x looking at the origin with +z up: right = +y, down = -z, forward = -x.
FFKSM_ROTATION = ((0.0, 0.0, -1.0), (1.0, 0.0, 0.0), (0.0, -1.0, 0.0))
# OpenGL (MuJoCo) camera axes from OpenCV's: y and z flip.
_CV_TO_GL = np.diag([1.0, -1.0, -1.0])
ORTHONORMAL_TOL = 1e-6
# A camera's default depth range: its distance to the base origin -/+ this margin (FFKSM: 1 m -> 0.6 .. 1.4 m).
DEPTH_MARGIN = 0.4


def _finite(value: object, name: str, shape: tuple[int, ...]) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"camera {name} must be numbers of shape {shape}, got {value!r}") from None
    if arr.shape != shape or not np.all(np.isfinite(arr)):
        raise ValueError(f"camera {name} must be finite numbers of shape {shape}, got {value!r}")
    return arr


def _positive_int(value: object, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value <= 0:
        raise ValueError(f"camera {name} must be a positive int (pixels), got {value!r}")
    return int(value)


def check_rotation(rotation: object, name: str = "rotation") -> np.ndarray:
    """(3, 3) float64 proper rotation (R^T R = I and det +1 within ``ORTHONORMAL_TOL``), or ValueError."""
    r = _finite(rotation, name, (3, 3))
    err = float(np.abs(r.T @ r - np.eye(3)).max())
    if err > ORTHONORMAL_TOL or np.linalg.det(r) < 0:
        raise ValueError(
            f"camera {name} must be orthonormal with determinant +1 (columns: the camera's x right, y down, "
            f"z forward in the base frame); |R^T R - I| = {err:.3g}, det = {np.linalg.det(r):.6g}"
        )
    return r


def default_depth_range(position: object) -> tuple[float, float]:
    """(near, far) metres for a camera at ``position``: its distance to the base origin -/+ ``DEPTH_MARGIN``."""
    d = float(np.linalg.norm(np.asarray(position, dtype=np.float64)))
    return max(0.05, d - DEPTH_MARGIN), d + DEPTH_MARGIN


@dataclass(frozen=True)
class CameraSpec:
    """A pinhole camera: intrinsics in pixels, pose in the base frame, optional lens distortion.

    Attributes:
        fx, fy: focal lengths, pixels (> 0). cx, cy: principal point, pixels from the top-left corner.
        width, height: image size, pixels.
        rotation: (3, 3) R_world_from_camera, OpenCV axes (x right, y down, z forward); see the module doc.
        position: (3,) camera centre in the base frame, metres (the camera YAML's ``translation``).
        distortion: OpenCV (k1, k2, p1, p2, k3) of the raw sensor image; zeros for an ideal pinhole.
        near, far: the depth range (metres along each ray) where a self-model samples.
    """

    fx: float = FFKSM_FOCAL
    fy: float = FFKSM_FOCAL
    cx: float = FFKSM_SIZE / 2.0
    cy: float = FFKSM_SIZE / 2.0
    width: int = FFKSM_SIZE
    height: int = FFKSM_SIZE
    rotation: tuple[tuple[float, float, float], ...] = FFKSM_ROTATION
    position: tuple[float, float, float] = (1.0, 0.0, 0.0)
    distortion: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)
    near: float = 0.6
    far: float = 1.4

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "width", _positive_int(self.width, "width"))
        set_(self, "height", _positive_int(self.height, "height"))
        for name in ("fx", "fy", "cx", "cy", "near", "far"):
            set_(self, name, float(_finite(getattr(self, name), name, ())))
        if self.fx <= 0 or self.fy <= 0:
            raise ValueError(f"camera focal lengths fx, fy must be > 0 pixels, got {self.fx!r}, {self.fy!r}")
        if not 0.0 < self.near < self.far:
            raise ValueError(f"camera near/far must satisfy 0 < near < far, got {self.near!r}, {self.far!r}")
        set_(self, "rotation", tuple(tuple(float(v) for v in row) for row in check_rotation(self.rotation)))
        set_(self, "position", tuple(float(v) for v in _finite(self.position, "position", (3,))))
        set_(self, "distortion", tuple(float(v) for v in _finite(self.distortion, "distortion", (5,))))

    # -- construction ----------------------------------------------------------------------------------------
    @classmethod
    def look_at(
        cls,
        position: object = (1.0, 0.0, 0.0),
        target: object = (0.0, 0.0, 0.0),
        up: object = (0.0, 0.0, 1.0),
        fovy_deg: float = FFKSM_FOVY_DEG,
        width: int = FFKSM_SIZE,
        height: int | None = None,
        near: float | None = None,
        far: float | None = None,
    ) -> CameraSpec:
        """A square-pixel camera at ``position`` looking at ``target``, ``up`` towards the image top,
        principal point at the image centre; ``height`` defaults to ``width``, near/far to
        :func:`default_depth_range`."""
        height = width if height is None else height
        if not 0.0 < float(fovy_deg) < 180.0:
            raise ValueError(f"camera fovy_deg must be in (0, 180), got {fovy_deg!r}")
        pos = _finite(position, "position", (3,))
        forward = _finite(target, "look_at target", (3,)) - pos
        if np.linalg.norm(forward) < 1e-9:
            raise ValueError(f"camera position {position!r} must differ from its target {target!r}")
        forward = forward / np.linalg.norm(forward)
        right = np.cross(forward, _finite(up, "up", (3,)))
        if np.linalg.norm(right) < 1e-9:
            raise ValueError(f"camera up {up!r} must not be parallel to the viewing direction")
        right = right / np.linalg.norm(right)
        down = np.cross(forward, right)
        f = (_positive_int(height, "height") / 2.0) / math.tan(math.radians(float(fovy_deg)) / 2.0)
        lo, hi = default_depth_range(pos)
        return cls(
            fx=f, fy=f, cx=_positive_int(width, "width") / 2.0, cy=height / 2.0, width=width, height=height,
            rotation=np.stack([right, down, forward], axis=1), position=pos,
            near=lo if near is None else near, far=hi if far is None else far,
        )

    def replace(self, **changes: object) -> CameraSpec:
        """A copy with some fields changed (validated again)."""
        fields = {k: getattr(self, k) for k in self.__dataclass_fields__}
        return CameraSpec(**{**fields, **changes})

    def with_resolution(self, resolution: int) -> CameraSpec:
        """The camera of the square ``resolution`` x ``resolution`` image (see the module doc: centred square
        crop, then scaled); an already square camera is only scaled."""
        n = _positive_int(resolution, "resolution")
        top, left, side = self.square_crop()
        if (side, side, n) == (self.width, self.height, side):
            return self
        return self.replace(
            fx=self.fx * n / side, fy=self.fy * n / side, cx=(self.cx - left) * n / side,
            cy=(self.cy - top) * n / side, width=n, height=n,
        )

    def undistorted(self) -> CameraSpec:
        """The same camera without lens distortion (what undistorted frames were taken with)."""
        return self.replace(distortion=(0.0,) * 5)

    # -- geometry --------------------------------------------------------------------------------------------
    def square_crop(self) -> tuple[int, int, int]:
        """(top, left, side): the centred square of side ``min(width, height)`` used by :meth:`with_resolution`."""
        side = min(self.width, self.height)
        return (self.height - side) // 2, (self.width - side) // 2, side

    def intrinsics(self) -> tuple[float, float, float, float]:
        """(fx, fy, cx, cy) in pixels."""
        return self.fx, self.fy, self.cx, self.cy

    def opencv_matrix(self) -> np.ndarray:
        """(3, 3) float64 camera matrix K as OpenCV uses it (``cv2.undistort``, ``cv2.projectPoints``): OpenCV
        puts pixel centres at integer coordinates, so its principal point is (cx - 0.5, cy - 0.5)."""
        return np.array([[self.fx, 0.0, self.cx - 0.5], [0.0, self.fy, self.cy - 0.5], [0.0, 0.0, 1.0]])

    def rotation_matrix(self) -> np.ndarray:
        """(3, 3) float64 R_world_from_camera, OpenCV axes (columns: right, down, forward)."""
        return np.array(self.rotation, dtype=np.float64)

    def gl_rotation(self) -> np.ndarray:
        """(3, 3) float64 camera-to-world rotation in OpenGL/MuJoCo axes (columns: right, up, backward)."""
        return self.rotation_matrix() @ _CV_TO_GL

    @property
    def forward(self) -> np.ndarray:
        """(3,) unit optical axis in the base frame."""
        return self.rotation_matrix()[:, 2].copy()

    @property
    def has_distortion(self) -> bool:
        return any(v != 0.0 for v in self.distortion)

    @property
    def is_square_pixel_centred(self) -> bool:
        """fx == fy and the principal point at the image centre: a camera MuJoCo's ``fovy`` describes alone."""
        return self.fx == self.fy and self.cx == self.width / 2.0 and self.cy == self.height / 2.0

    @property
    def resolution(self) -> int:
        """The side of a square camera, pixels (ValueError for a non-square one: see :meth:`with_resolution`)."""
        if self.width != self.height:
            raise ValueError(f"a {self.width}x{self.height} camera has no single resolution; use with_resolution(n)")
        return self.width

    @property
    def fovy_deg(self) -> float:
        """Vertical field of view through the image centre, degrees (exact for a centred principal point)."""
        return math.degrees(2.0 * math.atan((self.height / 2.0) / self.fy))

    def xyaxes(self) -> str:
        """The MJCF ``xyaxes`` attribute that places a MuJoCo camera with this orientation."""
        r = self.gl_rotation()
        return " ".join(f"{v:.10g}" for v in np.concatenate([r[:, 0], r[:, 1]]))

    def ray_directions(self) -> np.ndarray:
        """(H, W, 3) float64 unit world-frame directions through every pixel centre, from ``position``."""
        v, u = np.meshgrid(
            np.arange(self.height, dtype=np.float64) + 0.5, np.arange(self.width, dtype=np.float64) + 0.5,
            indexing="ij",
        )
        d_cam = np.stack([(u - self.cx) / self.fx, (v - self.cy) / self.fy, np.ones_like(u)], axis=-1)
        d = d_cam @ self.rotation_matrix().T
        return d / np.linalg.norm(d, axis=-1, keepdims=True)

    def rays(self, device: torch.device | str | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Every pixel's ray, row-major: origins (H*W, 3) and unit directions (H*W, 3), float32, world frame."""
        dirs = torch.from_numpy(self.ray_directions().reshape(-1, 3)).float()
        origins = torch.tensor(self.position, dtype=torch.float32).expand_as(dirs)
        return origins.contiguous().to(device), dirs.contiguous().to(device)

    def project(self, points, distort: bool = False):
        """Project (N, 3) world points to (N, 2) continuous pixel coordinates (u = column, v = row) and (N,)
        depth along the optical axis (positive in front). numpy in, numpy out; torch in, torch out (float64
        inside). ``distort``: the raw sensor's coordinates (OpenCV's model with ``distortion``)."""
        as_torch = isinstance(points, torch.Tensor)
        pts = points.detach().cpu().double().numpy() if as_torch else np.asarray(points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise ValueError(f"points must have shape (N, 3), got {tuple(pts.shape)}")
        p_cam = (pts - np.asarray(self.position)) @ self.rotation_matrix()
        depth = p_cam[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            x, y = p_cam[:, 0] / depth, p_cam[:, 1] / depth
        if distort:
            x, y = distort_normalised(x, y, self.distortion)
        uv = np.stack([self.cx + self.fx * x, self.cy + self.fy * y], axis=1)
        if as_torch:
            return torch.from_numpy(uv).to(points), torch.from_numpy(depth).to(points)
        return uv, depth

    # -- MuJoCo ----------------------------------------------------------------------------------------------
    def write_mujoco(self, model: mujoco.MjModel, cam_id: int) -> None:
        """Make MuJoCo camera ``cam_id`` of ``model`` this camera (rendered at ``width`` x ``height``).

        A square-pixel camera with a centred principal point is written as ``fovy`` (double precision, as the
        simulator always did); any other as MuJoCo's intrinsics (``sensorsize`` in pixels, ``cam_intrinsic`` =
        focal lengths and the principal point's offset from the image centre, float32: a residual below
        1e-7 of the focal length). Lens distortion is not rendered: renders are of the undistorted pinhole.
        """
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, self.gl_rotation().reshape(-1))
        model.cam_pos[cam_id] = self.position
        model.cam_quat[cam_id] = quat
        model.cam_fovy[cam_id] = self.fovy_deg
        if self.is_square_pixel_centred:
            model.cam_sensorsize[cam_id] = 0.0
            model.cam_intrinsic[cam_id] = (0.01, 0.01, 0.0, 0.0)  # MuJoCo's defaults, unused without a sensor
        else:
            model.cam_sensorsize[cam_id] = (self.width, self.height)
            model.cam_intrinsic[cam_id] = (
                self.fx, self.fy, self.width / 2.0 - self.cx, self.height / 2.0 - self.cy,
            )
        model.cam_resolution[cam_id] = (self.width, self.height)


def distort_normalised(x: np.ndarray, y: np.ndarray, coeffs: tuple[float, ...]) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV's radial-tangential model on normalised coordinates: (x, y) ideal -> (x_d, y_d) raw."""
    k1, k2, p1, p2, k3 = coeffs
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    return xd, yd

"""The pinhole camera of the simulated arm, in the same convention as MuJoCo's renderer.

Conventions (all in metres and world frame unless stated):
- Camera frame is OpenGL's: the camera looks along its -z axis, +y is image up, +x is image right.
- ``rotation()`` is the camera-to-world rotation: its columns are the camera's x, y, z axes in world
  coordinates, so ``p_world = position + R @ p_cam``.
- Pixel (row i, column j) has its centre at continuous image coordinates (u, v) = (j + 0.5, i + 0.5), row 0
  at the top of the image. A camera-frame point (x, y, z) with z < 0 projects to
  u = cx + fx * x / -z, v = cy - fy * y / -z.
- The principal point is the image centre (cx = cy = resolution / 2), and
  fx = fy = (resolution / 2) / tan(fovy / 2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


def _vec3(value, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"camera {name} must be 3 finite numbers, got {value!r}")
    return arr


@dataclass(frozen=True)
class CameraSpec:
    """A square pinhole camera looking from ``position`` at ``look_at`` with ``up`` towards the image top.

    ``near`` and ``far`` bound the depth range where a self-model samples its rays (metres along each ray).
    """

    position: tuple[float, float, float] = (1.0, 0.0, 0.0)
    look_at: tuple[float, float, float] = (0.0, 0.0, 0.0)
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)
    fovy_deg: float = 42.0
    resolution: int = 100
    near: float = 0.6
    far: float = 1.4
    _R: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if (
            isinstance(self.resolution, bool)
            or not isinstance(self.resolution, (int, np.integer))
            or (self.resolution <= 0)
        ):
            raise ValueError(f"camera resolution must be a positive int, got {self.resolution!r}")
        if not 0.0 < float(self.fovy_deg) < 180.0:
            raise ValueError(f"camera fovy_deg must be in (0, 180), got {self.fovy_deg!r}")
        if not 0.0 < float(self.near) < float(self.far):
            raise ValueError(f"camera near/far must satisfy 0 < near < far, got {self.near!r}, {self.far!r}")
        pos = _vec3(self.position, "position")
        target = _vec3(self.look_at, "look_at")
        up = _vec3(self.up, "up")
        for name, arr in (("position", pos), ("look_at", target), ("up", up)):
            object.__setattr__(self, name, tuple(float(v) for v in arr))
        object.__setattr__(self, "resolution", int(self.resolution))
        object.__setattr__(self, "fovy_deg", float(self.fovy_deg))
        back = pos - target
        if np.linalg.norm(back) < 1e-9:
            raise ValueError(f"camera position {self.position!r} must differ from look_at {self.look_at!r}")
        z = back / np.linalg.norm(back)
        x = np.cross(up, z)
        if np.linalg.norm(x) < 1e-9:
            raise ValueError(f"camera up {self.up!r} must not be parallel to the viewing direction")
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        object.__setattr__(self, "_R", np.stack([x, y, z], axis=1))

    def intrinsics(self) -> tuple[float, float, float, float]:
        """(fx, fy, cx, cy) in pixels for the camera's resolution."""
        f = (self.resolution / 2.0) / math.tan(math.radians(self.fovy_deg) / 2.0)
        c = self.resolution / 2.0
        return f, f, c, c

    def rotation(self) -> np.ndarray:
        """(3, 3) float64 camera-to-world rotation (columns: camera x, y, z in world; looks along -z)."""
        return self._R.copy()

    def xyaxes(self) -> str:
        """The MJCF ``xyaxes`` attribute that places a MuJoCo camera with this orientation."""
        return " ".join(f"{v:.10g}" for v in np.concatenate([self._R[:, 0], self._R[:, 1]]))

    def with_resolution(self, resolution: int) -> CameraSpec:
        """The same camera rendering ``resolution`` x ``resolution`` pixels."""
        return CameraSpec(
            self.position, self.look_at, self.up, self.fovy_deg, resolution, self.near, self.far
        )

    def ray_directions(self) -> np.ndarray:
        """(H, W, 3) float64 unit world-frame directions through every pixel centre, from ``position``."""
        fx, fy, cx, cy = self.intrinsics()
        centres = np.arange(self.resolution, dtype=np.float64) + 0.5
        v, u = np.meshgrid(centres, centres, indexing="ij")
        d_cam = np.stack([(u - cx) / fx, -(v - cy) / fy, -np.ones_like(u)], axis=-1)
        d = d_cam @ self._R.T
        return d / np.linalg.norm(d, axis=-1, keepdims=True)

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project (N, 3) world points; returns (N, 2) continuous pixel coordinates (u = column, v = row)
        and (N,) depth along the viewing axis (positive in front of the camera)."""
        pts = np.asarray(points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise ValueError(f"points must have shape (N, 3), got {pts.shape}")
        p_cam = (pts - np.asarray(self.position, dtype=np.float64)) @ self._R
        depth = -p_cam[:, 2]
        fx, fy, cx, cy = self.intrinsics()
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = np.stack([cx + fx * p_cam[:, 0] / depth, cy - fy * p_cam[:, 1] / depth], axis=1)
        return uv, depth

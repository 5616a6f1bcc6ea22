"""The calibrated camera as a file: the ``selfmodel-camera/1`` YAML (format fixed in the project's RULES).

``python -m hardware.calibrate_camera`` writes it (atomically); the simulator, recordings and the self-model
read it through ``data.camera=PATH`` (their own reader). This module is the hardware side's small reader and
writer, used by the calibration, by the recorder (``camera.calibration``, stored in the manifest as values)
and by the preview, which projects the simulator's arm with it. Conventions (OpenCV's)::

    rotation     R_base_from_camera: columns = camera x (right), y (down), z (forward) in the arm's base frame
    translation  camera centre in the base frame, metres
    p_cam = R.T @ (p_base - translation);  u = fx * x / z + cx,  v = fy * y / z + cy  (+ distortion)

Pixel centres are at integer coordinates (OpenCV), so the simulator's camera (pixel centres at j + 0.5)
has cx = cy = resolution / 2 - 0.5 here (:func:`from_camera_spec`).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from selfmodel.io import atomic_write_text

FORMAT = "selfmodel-camera/1"
KEYS = ("format", "width", "height", "fx", "fy", "cx", "cy", "distortion", "rotation", "translation",
        "rms_reprojection_px")
GL_TO_CV = np.diag([1.0, -1.0, -1.0])  # OpenGL/MuJoCo camera axes (look along -z, y up) -> OpenCV's


@dataclass(frozen=True)
class CameraCalibration:
    """Intrinsics (pixels), distortion (k1, k2, p1, p2, k3) and pose in the arm's base frame (metres)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion: tuple[float, ...]
    rotation: tuple[tuple[float, float, float], ...]
    translation: tuple[float, float, float]
    rms_reprojection_px: float | None = None

    @property
    def K(self) -> np.ndarray:  # noqa: N802 - the usual name of the camera matrix
        """(3, 3) float64 camera matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def dist(self) -> np.ndarray:
        """(5,) float64 distortion coefficients, OpenCV order."""
        return np.asarray(self.distortion, dtype=np.float64)

    @property
    def R(self) -> np.ndarray:  # noqa: N802
        """(3, 3) float64 R_base_from_camera."""
        return np.asarray(self.rotation, dtype=np.float64)

    @property
    def position(self) -> np.ndarray:
        """(3,) float64 camera centre in the base frame, metres."""
        return np.asarray(self.translation, dtype=np.float64)

    def extrinsics(self) -> tuple[np.ndarray, np.ndarray]:
        """(rvec (3,), tvec (3,)) of the base-to-camera transform, as ``cv2.projectPoints`` takes them."""
        import cv2

        r_cam_from_base = self.R.T
        rvec, _ = cv2.Rodrigues(r_cam_from_base)
        return rvec.reshape(3), -r_cam_from_base @ self.position

    def project(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) base-frame points (m) -> (N, 2) pixel coordinates (u = column, v = row), with distortion."""
        import cv2

        rvec, tvec = self.extrinsics()
        uv, _ = cv2.projectPoints(np.asarray(points, np.float64).reshape(-1, 1, 3), rvec, tvec, self.K, self.dist)
        return uv.reshape(-1, 2)

    def for_training_frames(self, resolution: int, crop: bool = True) -> CameraCalibration:
        """The camera of the frames a recording stores: the centre square of this calibrated image (``crop``,
        as :func:`hardware.camera.to_training_frame` does) resized to ``resolution`` pixels. Pose and distortion
        (in normalised coordinates) stay; the camera matrix is cropped and scaled (pixel centres at integers:
        u' = (u - left + 0.5) * s - 0.5)."""
        w, h = (min(self.width, self.height),) * 2 if crop else (self.width, self.height)
        left, top = (self.width - w) // 2, (self.height - h) // 2
        sx, sy = resolution / w, resolution / h
        return CameraCalibration(
            width=resolution, height=resolution, fx=self.fx * sx, fy=self.fy * sy,
            cx=(self.cx - left + 0.5) * sx - 0.5, cy=(self.cy - top + 0.5) * sy - 0.5,
            distortion=self.distortion, rotation=self.rotation, translation=self.translation,
            rms_reprojection_px=None if self.rms_reprojection_px is None else self.rms_reprojection_px * sx,
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": FORMAT, "width": int(self.width), "height": int(self.height),
            "fx": float(self.fx), "fy": float(self.fy), "cx": float(self.cx), "cy": float(self.cy),
            "distortion": [float(v) for v in self.distortion],
            "rotation": [[float(v) for v in row] for row in self.rotation],
            "translation": [float(v) for v in self.translation],
            "rms_reprojection_px": None if self.rms_reprojection_px is None else float(self.rms_reprojection_px),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any], where: str = "camera YAML") -> CameraCalibration:
        """Validate a parsed camera YAML; ValueError naming ``where`` and the key otherwise."""
        if not isinstance(d, dict) or d.get("format") != FORMAT:
            got = d.get("format") if isinstance(d, dict) else type(d).__name__
            raise ValueError(f"{where}: format is {got!r}; expected {FORMAT!r}")
        unknown = sorted(set(d) - set(KEYS))
        if unknown:
            raise ValueError(f"{where}: unknown keys {unknown}; allowed: {list(KEYS)}")
        missing = [k for k in KEYS[:-1] if k not in d]
        if missing:
            raise ValueError(f"{where}: missing key {missing[0]!r}")

        def arr(key: str, shape: tuple[int, ...]) -> np.ndarray:
            try:
                a = np.asarray(d[key], dtype=np.float64)
            except (TypeError, ValueError):
                a = np.zeros(0)
            if a.shape != shape or not np.all(np.isfinite(a)):
                raise ValueError(f"{where}: {key} must be {shape} finite numbers, got {d[key]!r}")
            return a

        for key in ("width", "height"):
            if isinstance(d[key], bool) or not isinstance(d[key], int) or d[key] <= 0:
                raise ValueError(f"{where}: {key} must be a positive int (pixels), got {d[key]!r}")
        fx, fy, cx, cy = (float(arr(k, ())) for k in ("fx", "fy", "cx", "cy"))
        if fx <= 0 or fy <= 0:
            raise ValueError(f"{where}: fx and fy must be > 0 pixels, got {fx} and {fy}")
        rot = arr("rotation", (3, 3))
        if not np.allclose(rot.T @ rot, np.eye(3), atol=1e-5) or np.linalg.det(rot) < 0:
            raise ValueError(f"{where}: rotation is not a rotation matrix (orthonormal, det +1)")
        rms = d.get("rms_reprojection_px")
        return cls(
            width=d["width"], height=d["height"], fx=fx, fy=fy, cx=cx, cy=cy,
            distortion=tuple(arr("distortion", (5,)).tolist()),
            rotation=tuple(tuple(row) for row in rot.tolist()),
            translation=tuple(arr("translation", (3,)).tolist()),
            rms_reprojection_px=None if rms is None else float(rms),
        )


def read_camera_yaml(path: str | os.PathLike) -> CameraCalibration:
    """Read and validate a camera YAML; FileNotFoundError / ValueError naming the file otherwise."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"camera YAML {path} does not exist (python -m hardware.calibrate_camera writes one)")
    try:
        data = yaml.safe_load(path.read_text())
    except (yaml.YAMLError, UnicodeDecodeError) as e:
        raise ValueError(f"camera YAML {path} is not valid YAML: {' '.join(str(e).split())}") from None
    return CameraCalibration.from_dict(data, where=f"camera YAML {path}")


def write_camera_yaml(path: str | os.PathLike, calib: CameraCalibration, comment: str = "") -> Path:
    """Write ``calib`` atomically (temporary file + rename); returns the path."""
    head = "".join(f"# {line}\n" for line in comment.splitlines())
    return atomic_write_text(path, head + yaml.safe_dump(calib.to_dict(), sort_keys=False, default_flow_style=None))


def from_camera_spec(spec: Any) -> CameraCalibration:
    """The calibration of a ``sim.camera.CameraSpec`` (square, no distortion), in OpenCV's conventions."""
    fx, fy, cx, cy = spec.intrinsics()
    rot = spec.rotation() @ GL_TO_CV
    return CameraCalibration(
        width=spec.resolution, height=spec.resolution, fx=fx, fy=fy, cx=cx - 0.5, cy=cy - 0.5,
        distortion=(0.0,) * 5, rotation=tuple(tuple(r) for r in rot.tolist()),
        translation=tuple(float(v) for v in spec.position), rms_reprojection_px=0.0,
    )

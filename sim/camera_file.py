"""The camera YAML (``format: selfmodel-camera/1``): how a calibrated camera travels from ``hardware``'s
calibration to the simulator, recordings and the self-model (``data.camera=PATH``).

Why a file format of its own: the calibration is made once on the bench and read by every later run, so it is
checked here, on read, with one line naming the file and the key, before anything renders or trains.

The keys (see /work/coord/RULES.md; OpenCV conventions, metres, the arm's base frame)::

    format: selfmodel-camera/1
    width: 640                      # pixels of the calibrated image
    height: 480
    fx: 600.0                       # pixels
    fy: 600.0
    cx: 320.0
    cy: 240.0
    distortion: [k1, k2, p1, p2, k3]  # OpenCV order; zeros when none
    rotation: [[...], [...], [...]]   # R_base_from_camera: columns = camera x (right), y (down), z (forward)
    translation: [x, y, z]            # camera centre in the base frame, metres
    rms_reprojection_px: 0.3          # calibration residual (informational)

``fx, fy, cx, cy`` are OpenCV's camera matrix exactly as ``cv2.calibrateCamera`` returns it, whose pixel
centres lie at integer coordinates (a centred principal point of a 640x480 image is (319.5, 239.5)); the
:class:`~sim.camera.CameraSpec` read from it counts from the image corner, ``cx = cx_yaml + 0.5``. FFKSM's
camera is ``cx: 49.5, cy: 49.5`` for its 100 x 100 image.

Optional: ``near`` and ``far`` (metres along the rays where the self-model samples; default the camera's
distance to the base origin -/+ 0.4 m, FFKSM's 0.6 / 1.4 m for a camera 1 m away).

Example:
    >>> path = save_camera(CameraSpec(), "/tmp/ffksm_camera.yaml")
    >>> load_camera(path) == CameraSpec()
    True
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import yaml

from sim.camera import CameraSpec, check_rotation, default_depth_range

FORMAT = "selfmodel-camera/1"
REQUIRED_KEYS = ("format", "width", "height", "fx", "fy", "cx", "cy", "distortion", "rotation", "translation")
OPTIONAL_KEYS = ("rms_reprojection_px", "near", "far")


def _number(source: str, key: str, value: object, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
        raise ValueError(f"{source}: {key} must be a finite number, got {value!r}")
    if positive and value <= 0:
        raise ValueError(f"{source}: {key} must be > 0, got {value!r}")
    return float(value)


def _array(source: str, key: str, value: object, shape: tuple[int, ...], what: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        arr = np.zeros(0)
    if arr.shape != shape or not np.all(np.isfinite(arr)):
        raise ValueError(f"{source}: {key} must be {what}, got {value!r}")
    return arr


def camera_from_mapping(data: object, source: str = "camera") -> CameraSpec:
    """The :class:`CameraSpec` of a camera-YAML mapping; ValueError with one line naming ``source`` and the key."""
    if not isinstance(data, Mapping):
        raise ValueError(f"{source}: expected a mapping with keys {', '.join(REQUIRED_KEYS)}, got {data!r}")
    missing = [k for k in REQUIRED_KEYS if k not in data]
    if missing:
        raise ValueError(f"{source}: missing key {missing[0]!r} (a {FORMAT} file needs {', '.join(REQUIRED_KEYS)})")
    if data["format"] != FORMAT:
        raise ValueError(f"{source}: format must be {FORMAT!r}, got {data['format']!r}")
    unknown = sorted(set(data) - set(REQUIRED_KEYS) - set(OPTIONAL_KEYS))
    if unknown:
        raise ValueError(f"{source}: unknown key {unknown[0]!r}; allowed: {', '.join(REQUIRED_KEYS + OPTIONAL_KEYS)}")
    size = {}
    for key in ("width", "height"):
        value = data[key]
        if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
            raise ValueError(f"{source}: {key} must be a positive integer (pixels), got {value!r}")
        size[key] = value
    fx, fy = (_number(source, k, data[k], positive=True) for k in ("fx", "fy"))
    cx, cy = (_number(source, k, data[k]) for k in ("cx", "cy"))
    dist = _array(source, "distortion", data["distortion"], (5,), "5 numbers [k1, k2, p1, p2, k3]")
    rot = _array(source, "rotation", data["rotation"], (3, 3), "a 3x3 matrix (3 rows of 3 numbers)")
    try:
        check_rotation(rot)
    except ValueError as err:
        raise ValueError(f"{source}: rotation: {err}") from None
    pos = _array(source, "translation", data["translation"], (3,), "3 numbers [x, y, z] in metres")
    if "rms_reprojection_px" in data and data["rms_reprojection_px"] is not None:
        _number(source, "rms_reprojection_px", data["rms_reprojection_px"])
    near, far = default_depth_range(pos)
    near = _number(source, "near", data["near"], positive=True) if data.get("near") is not None else near
    far = _number(source, "far", data["far"], positive=True) if data.get("far") is not None else far
    if near >= far:
        raise ValueError(f"{source}: near must be < far, got near {near!r}, far {far!r}")
    # OpenCV's pixel centres are integers; CameraSpec's are at +0.5 (see sim.camera).
    return CameraSpec(fx=fx, fy=fy, cx=cx + 0.5, cy=cy + 0.5, width=size["width"], height=size["height"], rotation=rot,
                      position=pos, distortion=tuple(dist), near=near, far=far)


def load_camera(path: str | os.PathLike) -> CameraSpec:
    """Read a camera YAML; FileNotFoundError or ValueError with one line naming the file (and the key)."""
    file = Path(path).expanduser()
    if not file.is_file():
        raise FileNotFoundError(f"camera file {file} does not exist (data.camera=PATH: a {FORMAT} YAML)")
    try:
        data = yaml.safe_load(file.read_text())
    except (yaml.YAMLError, UnicodeDecodeError) as err:
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise ValueError(f"camera file {file} is not valid YAML: {first}") from None
    return camera_from_mapping(data, f"camera file {file}")


def camera_from_config(value: object, key: str = "data.camera") -> CameraSpec | None:
    """The camera a config value names: None (the caller's default camera), a camera-YAML path, or its mapping.
    Errors are one line starting with ``key``."""
    if value is None:
        return None
    try:
        if isinstance(value, (str, os.PathLike)):
            return load_camera(value)
        if isinstance(value, Mapping):
            return camera_from_mapping(value, "mapping")
    except FileNotFoundError as err:
        raise FileNotFoundError(f"{key}: {err}") from None
    except ValueError as err:
        raise ValueError(f"{key}: {err}") from None
    raise ValueError(f"{key} must be null (FFKSM's camera) or the path of a {FORMAT} YAML, got {value!r}")


def camera_to_mapping(camera: CameraSpec, rms_reprojection_px: float | None = None) -> dict:
    """The camera-YAML mapping of ``camera`` (``near``/``far`` only where they differ from the default)."""
    out = {
        "format": FORMAT, "width": camera.width, "height": camera.height,
        "fx": camera.fx, "fy": camera.fy, "cx": camera.cx - 0.5, "cy": camera.cy - 0.5,
        "distortion": list(camera.distortion), "rotation": [list(r) for r in camera.rotation],
        "translation": list(camera.position),
    }
    if rms_reprojection_px is not None:
        out["rms_reprojection_px"] = float(rms_reprojection_px)
    if (camera.near, camera.far) != default_depth_range(camera.position):
        out["near"], out["far"] = camera.near, camera.far
    return out


def save_camera(
    camera: CameraSpec, path: str | os.PathLike, rms_reprojection_px: float | None = None
) -> Path:
    """Write ``camera`` as a camera YAML atomically (a temporary file renamed over ``path``); returns the path."""
    file = Path(path)
    file.parent.mkdir(parents=True, exist_ok=True)
    text = yaml.safe_dump(camera_to_mapping(camera, rms_reprojection_px), sort_keys=False)
    fd, tmp = tempfile.mkstemp(dir=file.parent, prefix=f".{file.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, file)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return file

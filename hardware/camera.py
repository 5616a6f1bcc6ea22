"""Cameras for recording: OpenCV capture (device, path or video file) and a simulated one.

Every camera has ``read() -> (H, W, 3) uint8 RGB`` at its configured square training resolution and
``close()``. :class:`OpenCVCamera` crops the centre square of the sensor image (640×480 → 480×480; the
self-model needs square frames and a crop keeps the aspect ratio) and downsamples with area interpolation.
"""

from __future__ import annotations

import threading
import warnings
from pathlib import Path

import cv2
import numpy as np

from sim.camera import CameraSpec
from sim.camera_file import camera_to_mapping, load_camera


def center_square(frame: np.ndarray) -> np.ndarray:
    """The largest centred square of an (H, W, C) image."""
    h, w = frame.shape[:2]
    s = min(h, w)
    top, left = (h - s) // 2, (w - s) // 2
    return frame[top : top + s, left : left + s]


def to_training_frame(frame_bgr: np.ndarray, resolution: int, crop: bool = True) -> np.ndarray:
    """BGR capture (H, W, 3) uint8 -> RGB (resolution, resolution, 3) uint8, centre-cropped, area-resized."""
    if frame_bgr.ndim != 3 or frame_bgr.shape[2] != 3:
        raise ValueError(f"expected an (H, W, 3) colour frame, got shape {tuple(frame_bgr.shape)}")
    img = center_square(frame_bgr) if crop else frame_bgr
    if img.shape[:2] != (resolution, resolution):
        img = cv2.resize(img, (resolution, resolution), interpolation=cv2.INTER_AREA)
    return np.ascontiguousarray(img[:, :, ::-1])


class OpenCVCamera:
    """A USB camera, a device path, or a video file replayed frame by frame.

    Args:
        source: device index (``0``), device path (``/dev/video0``) or a video file.
        resolution: square output side, pixels (training resolution).
        capture_size: (width, height) requested from a live camera; None keeps the driver's default.
        exposure: fixed exposure in the driver's units (V4L2: 100 µs steps); None leaves auto exposure on.
        timeout: seconds to wait for a frame before raising TimeoutError.
        flush: frames grabbed and dropped before each read, so the frame shows the arm after it moved.
        crop: centre-crop to a square before resizing.
    """

    calibration: CameraSpec | None = None  # the calibrated camera (camera.calibration), set by open_camera

    def __init__(
        self,
        source: int | str = 0,
        resolution: int = 100,
        capture_size: tuple[int, int] | None = (640, 480),
        exposure: float | None = None,
        timeout: float = 2.0,
        flush: int = 2,
        crop: bool = True,
    ) -> None:
        if resolution < 8:
            raise ValueError(f"camera.resolution must be >= 8 px, got {resolution}")
        if timeout <= 0 or flush < 0:
            raise ValueError(f"camera.timeout must be > 0 and camera.flush >= 0, got {timeout} and {flush}")
        if isinstance(source, str) and source.isdigit():
            source = int(source)
        self.source, self.resolution, self.timeout = source, resolution, timeout
        self.flush, self.crop = flush, crop
        self.capture_size, self.exposure = capture_size, None if exposure is None else float(exposure)
        self.is_file = isinstance(source, str) and not source.startswith("/dev/")
        if isinstance(source, str) and not Path(source).exists():
            raise FileNotFoundError(f"camera source {source} does not exist")
        self._cap = cv2.VideoCapture(source)
        if not self._cap.isOpened():
            raise ConnectionError(f"cannot open camera {source!r} (check camera.source and permissions)")
        if not self.is_file:
            self._cap.set(cv2.CAP_PROP_BUFFERSIZE, 1)
            if capture_size is not None:
                self._cap.set(cv2.CAP_PROP_FRAME_WIDTH, capture_size[0])
                self._cap.set(cv2.CAP_PROP_FRAME_HEIGHT, capture_size[1])
            if exposure is not None:
                # V4L2 manual mode is 1 (0.25 on some backends); the driver may ignore either
                manual = self._cap.set(cv2.CAP_PROP_AUTO_EXPOSURE, 1) or self._cap.set(
                    cv2.CAP_PROP_AUTO_EXPOSURE, 0.25
                )
                if not (manual and self._cap.set(cv2.CAP_PROP_EXPOSURE, float(exposure))):
                    msg = f"camera {source!r} does not allow a fixed exposure; auto exposure stays on"
                    warnings.warn(msg, stacklevel=2)

    def _grab(self) -> np.ndarray:
        """One frame, or TimeoutError after ``timeout`` s (a live capture can block forever)."""
        box: dict[str, object] = {}

        def work() -> None:
            try:
                for _ in range(0 if self.is_file else self.flush):
                    self._cap.grab()
                box["ok"], box["frame"] = self._cap.read()
            except Exception as e:  # re-raised in the caller's thread
                box["error"] = e

        t = threading.Thread(target=work, daemon=True)
        t.start()
        t.join(self.timeout)
        if t.is_alive():
            raise TimeoutError(f"no frame from camera {self.source!r} within {self.timeout} s")
        if "error" in box:
            raise box["error"]  # type: ignore[misc]
        if not box.get("ok"):
            if self.is_file:
                raise EOFError(f"video {self.source} has no more frames")
            raise TimeoutError(f"camera {self.source!r} returned no frame")
        return box["frame"]  # type: ignore[return-value]

    def read(self) -> np.ndarray:
        """The next frame: (resolution, resolution, 3) uint8 RGB."""
        return to_training_frame(self._grab(), self.resolution, self.crop)

    def read_full(self) -> np.ndarray:
        """The next frame as the sensor gives it: (H, W, 3) uint8 BGR (what the camera calibration sees)."""
        return self._grab()

    def info(self) -> dict:
        """Structured settings stored in a recording's manifest (what resuming must not change)."""
        return {
            "type": "opencv",
            "source": self.source,
            "resolution": self.resolution,
            "capture_size": None if self.capture_size is None else [int(v) for v in self.capture_size],
            "sensor_size": [int(self._cap.get(cv2.CAP_PROP_FRAME_WIDTH)),
                            int(self._cap.get(cv2.CAP_PROP_FRAME_HEIGHT))],
            "exposure": self.exposure,
            "crop": self.crop,
            "flush": self.flush,
            "calibration": None if self.calibration is None else camera_to_mapping(self.calibration),
        }

    def close(self) -> None:
        self._cap.release()

    def __enter__(self) -> OpenCVCamera:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class SimCamera:
    """Frames of a :class:`~hardware.sim_arm.SimArmBus` in its current pose, at the bus's resolution."""

    calibration: CameraSpec | None = None

    def __init__(self, bus) -> None:
        self.bus = bus
        self.resolution = bus.resolution

    def read(self) -> np.ndarray:
        """(resolution, resolution, 3) uint8 RGB."""
        return self.bus.render()

    def read_full(self) -> np.ndarray:
        """The rendered frame as BGR (H, W, 3) uint8, like :meth:`OpenCVCamera.read_full`."""
        return np.ascontiguousarray(self.read()[:, :, ::-1])

    def info(self) -> dict:
        """Structured settings of the simulated camera (its camera-YAML mapping), never a repr."""
        return {
            "type": "sim", "resolution": self.resolution, "variant": self.bus.variant,
            "camera": camera_to_mapping(self.bus.simulator.camera),
            "calibration": None if self.calibration is None else camera_to_mapping(self.calibration),
        }

    def close(self) -> None:
        pass

    def __enter__(self) -> SimCamera:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def open_camera(settings: dict, resolution: int, sim_bus=None):
    """The camera of a command: ``SimCamera(sim_bus)`` when a simulated bus is given, else an
    :class:`OpenCVCamera` from the ``camera`` settings. ``camera.calibration`` (a camera YAML of
    ``python -m hardware.calibrate_camera``, or null) is read with ``sim.camera_file.load_camera`` and its
    values stored in ``info()``."""
    settings = dict(settings)
    calibration = settings.pop("calibration", None)
    cam = SimCamera(sim_bus) if sim_bus is not None else OpenCVCamera(resolution=resolution, **settings)
    if calibration is not None:
        try:
            cam.calibration = load_camera(calibration)
        except (FileNotFoundError, ValueError) as err:
            cam.close()
            raise type(err)(f"camera.calibration: {err}") from None
    return cam

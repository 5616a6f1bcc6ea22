"""Recorded camera frames made into the project's square images of a calibrated pinhole.

Why: a real camera has lens distortion and a 4:3 sensor; the self-model casts the rays of an ideal, square
pinhole (``sim.camera.CameraSpec.with_resolution``). Frames are therefore undistorted with OpenCV's model
(:func:`undistort`: ``cv2.undistort``'s map with the camera's own matrix, so the intrinsics do not change,
but with the border replicated instead of black, which a colour threshold would take for the arm), then
mapped exactly as the camera is: the centred square of side ``min(width, height)`` is kept and resized to
``resolution`` pixels (:func:`square_frames`, area interpolation when shrinking).

Frames may come at the calibrated size (``width`` x ``height``) or already cut to that centred square and
downsampled (what ``hardware.camera.OpenCVCamera`` records by default). Distortion coefficients act on
normalised coordinates, so undistorting the smaller square with the square camera's matrix is the same
operation at a lower resolution: :func:`calibrated_frames` takes either.

Shapes: frames are (N, H, W, 3) uint8 RGB (numpy, as recordings store them).

Example:
    >>> from sim.camera import CameraSpec
    >>> cam = CameraSpec(fx=600.0, fy=600.0, cx=320.0, cy=240.0, width=640, height=480)
    >>> calibrated_frames(np.zeros((2, 480, 640, 3), np.uint8), cam, 100).shape
    (2, 100, 100, 3)
"""

from __future__ import annotations

import cv2
import numpy as np

from sim.camera import CameraSpec


def _check_frames(frames: np.ndarray) -> np.ndarray:
    arr = np.asarray(frames)
    if arr.ndim != 4 or arr.shape[-1] != 3 or arr.dtype != np.uint8:
        raise ValueError(f"frames must be (N, H, W, 3) uint8 RGB, got {arr.dtype} {tuple(arr.shape)}")
    return arr


def resize_square(frames: np.ndarray, resolution: int) -> np.ndarray:
    """(N, s, s, 3) uint8 -> (N, resolution, resolution, 3) uint8 (area interpolation when shrinking)."""
    frames = _check_frames(frames)
    if frames.shape[1:3] == (resolution, resolution):
        return frames
    interp = cv2.INTER_AREA if frames.shape[1] > resolution else cv2.INTER_LINEAR
    return np.stack([cv2.resize(f, (resolution, resolution), interpolation=interp) for f in frames])


def undistort(frames: np.ndarray, camera: CameraSpec) -> np.ndarray:
    """Frames of ``camera`` (N, camera.height, camera.width, 3) as its ideal pinhole would see them
    (same intrinsics, no distortion); frames are returned unchanged when the camera has none."""
    frames = _check_frames(frames)
    if frames.shape[1:3] != (camera.height, camera.width):
        raise ValueError(
            f"frames of {frames.shape[2]}x{frames.shape[1]} px do not match the camera's "
            f"{camera.width}x{camera.height}"
        )
    if not camera.has_distortion:
        return frames
    k, dist = camera.opencv_matrix(), np.asarray(camera.distortion, dtype=np.float64)
    map_x, map_y = cv2.initUndistortRectifyMap(k, dist, None, k, (camera.width, camera.height), cv2.CV_32FC1)
    return np.stack([cv2.remap(f, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE) for f in frames])


def square_frames(frames: np.ndarray, camera: CameraSpec, resolution: int) -> np.ndarray:
    """The centred square of ``camera``'s frames resized to ``resolution``: the images of
    ``camera.with_resolution(resolution)``."""
    frames = _check_frames(frames)
    top, left, side = camera.square_crop()
    return resize_square(frames[:, top : top + side, left : left + side], resolution)


def calibrated_frames(frames: np.ndarray, camera: CameraSpec, resolution: int) -> np.ndarray:
    """Recorded frames -> undistorted square frames of ``camera.with_resolution(resolution)``.

    ``frames`` are either at the calibrated size or already the centred square (any side); anything else is a
    ValueError naming both sizes.
    """
    frames = _check_frames(frames)
    h, w = frames.shape[1:3]
    if (h, w) == (camera.height, camera.width):
        return square_frames(undistort(frames, camera), camera, resolution)
    if h == w:
        return resize_square(undistort(frames, camera.with_resolution(h)), resolution)
    raise ValueError(
        f"frames of {w}x{h} px fit neither the camera's calibrated {camera.width}x{camera.height} nor its "
        f"centred square"
    )

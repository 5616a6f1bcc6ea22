"""ChArUco camera calibration: intrinsics and distortion from several views, the pose from one known placement.

A ChArUco board is a chessboard whose white squares hold ArUco markers, so every detected inner corner is
identified even when part of the board is hidden. The board frame (OpenCV's) has its origin at the outer
top-left corner of the chessboard as printed, x to the right, y down the printed page, z into the board.

- :func:`calibrate_intrinsics`: ``cv2.calibrateCamera`` on the corners of several views (tilted, at several
  distances, covering the image) gives the camera matrix, the distortion (k1, k2, p1, p2, k3) and the RMS
  reprojection error in pixels.
- :func:`camera_pose`: ``cv2.solvePnP`` on one view of the board lying at a known place on the arm's base
  (``R_base_from_board``, ``t_base_from_board``: where its origin is and how its axes point, in the base frame)
  gives the camera's rotation and centre in the base frame.

Uses the ``cv2.aruco.CharucoDetector`` / ``CharucoBoard.matchImagePoints`` API of OpenCV >= 4.7.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from sim.camera import CameraSpec, default_depth_range

MIN_CORNERS = 6  # fewer corners in a view say nothing reliable about it


@dataclass(frozen=True)
class BoardSpec:
    """A ChArUco board: squares across and down, square and marker side (metres), ArUco dictionary name."""

    squares_x: int = 7
    squares_y: int = 5
    square: float = 0.04
    marker: float = 0.03
    dictionary: str = "DICT_4X4_50"

    def __post_init__(self) -> None:
        if self.squares_x < 3 or self.squares_y < 3:
            raise ValueError(f"board.squares_x/squares_y = {self.squares_x}/{self.squares_y}; need >= 3 each")
        if not 0 < self.marker < self.square:
            raise ValueError(f"board.marker = {self.marker} m must be > 0 and below board.square = {self.square} m")
        if not hasattr(cv2.aruco, self.dictionary):
            raise ValueError(f"board.dictionary = {self.dictionary!r} is not an OpenCV ArUco dictionary")

    def board(self) -> cv2.aruco.CharucoBoard:
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard((self.squares_x, self.squares_y), self.square, self.marker, d)

    def image(self, px_per_square: int, margin_px: int = 0) -> np.ndarray:
        """The printable board, (H, W) uint8, ``px_per_square`` pixels per square plus a white margin."""
        size = (self.squares_x * px_per_square + 2 * margin_px, self.squares_y * px_per_square + 2 * margin_px)
        return self.board().generateImage(size, marginSize=margin_px, borderBits=1)


def detect(spec: BoardSpec, image: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """Board corners in one image: (object points (N, 3) m, image points (N, 2) px), or None if < 6 found."""
    gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
    board = spec.board()
    corners, ids, _, _ = cv2.aruco.CharucoDetector(board).detectBoard(gray)
    if ids is None or len(ids) < MIN_CORNERS:
        return None
    obj, img = board.matchImagePoints(corners, ids)
    return obj.reshape(-1, 3).astype(np.float32), img.reshape(-1, 2).astype(np.float32)


def calibrate_intrinsics(
    spec: BoardSpec, images: list[np.ndarray], fix_k3: bool = True
) -> tuple[np.ndarray, np.ndarray, float, int]:
    """(K (3, 3), distortion (5,), RMS reprojection error px, views used) from views of the board.

    Raises ValueError when fewer than 4 views show the board.
    """
    if not images:
        raise ValueError("no calibration images")
    size = images[0].shape[1], images[0].shape[0]
    objs, imgs = [], []
    for im in images:
        if (im.shape[1], im.shape[0]) != size:
            raise ValueError(f"calibration images differ in size: {size} and {(im.shape[1], im.shape[0])}")
        if (found := detect(spec, im)) is not None:
            objs.append(found[0])
            imgs.append(found[1])
    if len(objs) < 4:
        raise ValueError(
            f"the board was found in {len(objs)} of {len(images)} images; need >= 4 views (check board.* settings "
            "against the printed board: squares, dictionary)"
        )
    flags = cv2.CALIB_FIX_K3 if fix_k3 else 0
    rms, K, dist, _, _ = cv2.calibrateCamera(objs, imgs, size, None, None, flags=flags)
    return K, dist.reshape(-1)[:5], float(rms), len(objs)


def camera_pose(
    spec: BoardSpec, image: np.ndarray, K: np.ndarray, dist: np.ndarray,
    r_base_from_board: np.ndarray, t_base_from_board: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, float]:
    """(R_base_from_camera (3, 3), camera centre in the base frame (3,) m, RMS reprojection px) from one view of
    the board at its known place."""
    found = detect(spec, image)
    if found is None:
        raise ValueError("the board at its known place on the base was not found in the pose image")
    obj, img = found
    ok, rvec, tvec = cv2.solvePnP(obj, img, K, dist, flags=cv2.SOLVEPNP_ITERATIVE)
    if not ok:
        raise ValueError("solvePnP failed on the pose image")
    proj, _ = cv2.projectPoints(obj, rvec, tvec, K, dist)
    rms = float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - img) ** 2, axis=1))))
    r_cam_from_board, _ = cv2.Rodrigues(rvec)
    centre_board = -r_cam_from_board.T @ tvec.reshape(3)
    r_base = np.asarray(r_base_from_board, np.float64)
    rotation = r_base @ r_cam_from_board.T
    centre = r_base @ centre_board + np.asarray(t_base_from_board, np.float64)
    return rotation, centre, rms


def calibrate(
    spec: BoardSpec, views: list[np.ndarray], pose_view: np.ndarray,
    r_base_from_board: np.ndarray, t_base_from_board: np.ndarray, fix_k3: bool = True,
) -> tuple[CameraSpec, float, int]:
    """(the calibrated camera, RMS reprojection error px, views used): intrinsics from ``views`` (and the pose
    view), pose from ``pose_view``. The camera is a :class:`sim.camera.CameraSpec` (pixel centres at +0.5, so
    its cx = OpenCV's cx + 0.5), ready for ``sim.camera_file.save_camera``."""
    K, dist, rms, used = calibrate_intrinsics(spec, [*views, pose_view], fix_k3)
    rotation, centre, _ = camera_pose(spec, pose_view, K, dist, r_base_from_board, t_base_from_board)
    h, w = pose_view.shape[:2]
    near, far = default_depth_range(centre)
    camera = CameraSpec(
        fx=float(K[0, 0]), fy=float(K[1, 1]), cx=float(K[0, 2]) + 0.5, cy=float(K[1, 2]) + 0.5, width=w, height=h,
        rotation=rotation, position=centre, distortion=tuple(float(v) for v in dist), near=near, far=far,
    )
    return camera, rms, used

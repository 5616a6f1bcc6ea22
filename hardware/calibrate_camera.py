"""Calibrate the camera against the arm: ``python -m hardware.calibrate_camera images=DIR pose_image=FILE``.

Intrinsics and distortion come from several photos of a ChArUco board (``images``: a folder of PNG/JPEG
views, tilted, at several distances, covering the image), the camera's pose in the arm's base frame from one
photo of the board lying at a known place on the base (``pose_image``, ``board_pose``). The result is the
camera YAML of the project (``selfmodel-camera/1``), written atomically to ``out``; ``data.camera=PATH`` reads
it in sim, recordings and the self-model, ``camera.calibration=PATH`` stores it in a recording's manifest.

``capture=N`` first takes N photos with ``camera.source`` (one every ``capture_interval`` s: move the board
between them) into ``images``; ``print=board.pdf`` (or ``.png``) only writes the board to print, at
``print_dpi`` with squares of ``board.square`` metres. Settings: ``conf/hardware/calibrate_camera.yaml``.
"""

from __future__ import annotations

import time
from pathlib import Path

import cv2
import numpy as np
from omegaconf import DictConfig
from PIL import Image

from hardware.camera import OpenCVCamera
from hardware.charuco import BoardSpec, calibrate
from hardware.cli import as_dict, run_command
from selfmodel.base.atomic import atomic_write
from sim.camera import CameraSpec
from sim.camera_file import save_camera

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp")
GOOD_RMS_PX = 0.5  # reprojection residual below which a calibration is good (see docs/real_arm.md)


def board_spec(cfg: DictConfig) -> BoardSpec:
    return BoardSpec(**as_dict(cfg.board))


def print_board(spec: BoardSpec, path: str | Path, dpi: int) -> Path:
    """Write the board at true size (``spec.square`` metres per square at ``dpi``) as PNG or PDF; atomically."""
    path = Path(path)
    if path.suffix.lower() not in (".png", ".pdf"):
        raise ValueError(f"print = {path}; the board is written as .png or .pdf")
    if dpi < 72:
        raise ValueError(f"print_dpi = {dpi}; need >= 72")
    px = int(round(spec.square / 0.0254 * dpi))
    image = Image.fromarray(spec.image(px, margin_px=px // 2))
    fmt = "PDF" if path.suffix.lower() == ".pdf" else "PNG"
    return atomic_write(path, lambda f: image.save(f, format=fmt, resolution=float(dpi), dpi=(dpi, dpi)))


def load_images(folder: str | Path) -> list[np.ndarray]:
    folder = Path(folder)
    if not folder.is_dir():
        raise FileNotFoundError(f"images = {folder} is not a folder of calibration photos")
    files = sorted(f for f in folder.iterdir() if f.suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise FileNotFoundError(f"images = {folder} holds no {'/'.join(IMAGE_SUFFIXES)} files")
    return [read_image(f) for f in files]


def read_image(path: str | Path) -> np.ndarray:
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise FileNotFoundError(f"cannot read image {path}")
    return image


def capture(cfg: DictConfig, n: int, folder: Path) -> None:
    settings = {k: v for k, v in as_dict(cfg.camera).items() if k != "calibration"}
    folder.mkdir(parents=True, exist_ok=True)
    with OpenCVCamera(resolution=8, **settings) as cam:
        for i in range(n):
            time.sleep(float(cfg.capture_interval))
            cv2.imwrite(str(folder / f"view_{i:03d}.png"), cam.read_full())
            print(f"captured {folder / f'view_{i:03d}.png'}")


def run(cfg: DictConfig) -> CameraSpec | Path:
    spec = board_spec(cfg)
    if cfg.print:
        path = print_board(spec, cfg.print, int(cfg.print_dpi))
        print(f"{path}: {spec.squares_x}x{spec.squares_y} ChArUco board, {spec.square * 1000:g} mm squares, "
              f"{spec.marker * 1000:g} mm markers, {spec.dictionary}; print at 100 % and measure one square")
        return path
    if cfg.images is None or cfg.pose_image is None:
        raise ValueError("images and pose_image are required (or print=board.pdf to write the board)")
    if int(cfg.capture) > 0:
        capture(cfg, int(cfg.capture), Path(cfg.images))
    pose = as_dict(cfg.board_pose)
    r_base_from_board = np.asarray(pose["rotation"], np.float64)
    if r_base_from_board.shape != (3, 3) or not np.allclose(r_base_from_board.T @ r_base_from_board, np.eye(3),
                                                              atol=1e-6):
        raise ValueError(f"board_pose.rotation = {pose['rotation']}; need a 3x3 rotation matrix")
    camera, rms, used = calibrate(spec, load_images(cfg.images), read_image(cfg.pose_image), r_base_from_board,
                                  np.asarray(pose["position"], np.float64), fix_k3=bool(cfg.fix_k3))
    save_camera(camera, cfg.out, rms_reprojection_px=rms)
    verdict = "good" if rms <= GOOD_RMS_PX else "too high: retake the views (docs/real_arm.md)"
    print(f"{cfg.out}: fx {camera.fx:.1f} fy {camera.fy:.1f} px, centre ({camera.cx - 0.5:.1f}, {camera.cy - 0.5:.1f}) "
          f"(OpenCV), camera at {np.round(camera.position, 4).tolist()} m in the base frame, {used} views, "
          f"residual {rms:.3f} px ({verdict})")
    return camera


def main(argv: list[str] | None = None) -> CameraSpec | Path | None:
    return run_command("calibrate_camera", run, __doc__, argv)


if __name__ == "__main__":
    main()

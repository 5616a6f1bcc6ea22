"""Look before a long recording: ``python -m hardware.preview [--sim] [out=preview.png] [key=value ...]``.

Moves the arm slowly (``preview.max_velocity``, never above ``arm.max_velocity``) through the rest pose and a
few poses of the recording's sequence, all inside ``arm.limits`` and collision-free, and for each one puts
side by side, in a PNG contact sheet (headless: no window):

1. the camera image with the simulator's silhouette of the *measured* angles drawn over it (surface points of
   ``sim.arm.ArmSimulator`` projected with the calibrated camera, ``camera.calibration``, by
   ``cv2.projectPoints``): if it does not sit on the arm, the calibration, the offsets or the directions are
   wrong;
2. the colour-threshold mask (``selfmodel.segment.color``) of the training frame: it must show the links and
   nothing else, or the lighting and the wall are not right;
3. the learned mask (``selfmodel.segment.learned``, the shipped checkpoint by default).

Each row is also scored: the share of silhouette points that land on the colour mask (near 1 when camera,
calibration and lighting agree). ``--sim`` runs the same on the simulated arm and its camera.
Settings: ``conf/hardware/preview.yaml`` (+ ``xl330.yaml``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch
from omegaconf import DictConfig

from hardware.camera import to_training_frame
from hardware.cli import as_dict, run_command
from hardware.config import ArmConfig
from hardware.record import (
    arm_simulator,
    check_source,
    open_arm,
    pose_for_index,
    reachable_from_rest,
    robot_options,
)
from selfmodel.base.atomic import atomic_write_bytes
from selfmodel.segment.color import color_threshold_mask
from selfmodel.segment.learned import LearnedSegmenter
from sim.arm import ArmSimulator
from sim.camera import CameraSpec

TILE = 240  # contact-sheet tile side, pixels
SILHOUETTE = (0, 255, 0)  # BGR


@dataclass
class PreviewRow:
    q: np.ndarray  # measured angles, rad
    on_mask: float  # share of projected silhouette points on the colour mask
    tiles: list[np.ndarray]  # BGR tiles (TILE, TILE, 3)


def silhouette_points(simulator: ArmSimulator, camera: CameraSpec, q: np.ndarray, n: int) -> np.ndarray:
    """(n, 2) pixel coordinates (OpenCV's: pixel centres at integers) of the simulated arm's surface at ``q`` in
    the raw (distorted) image of the calibrated ``camera``."""
    pts = simulator.surface_points(q, n, rng=0).astype(np.float64)
    uv, _ = camera.project(pts, distort=True)
    return uv - 0.5


def on_mask_share(uv: np.ndarray, mask: np.ndarray, slack_px: int = 1) -> float:
    """Share of points (N, 2) inside the image that fall on ``mask`` (H, W) bool, or within ``slack_px`` pixels
    of it (edge pixels are blended with the wall); NaN if no point is inside the image."""
    if slack_px > 0:
        kernel = np.ones((2 * slack_px + 1, 2 * slack_px + 1), np.uint8)
        mask = cv2.dilate(mask.astype(np.uint8), kernel).astype(bool)
    h, w = mask.shape
    ij = np.round(uv).astype(int)
    inside = (ij[:, 0] >= 0) & (ij[:, 0] < w) & (ij[:, 1] >= 0) & (ij[:, 1] < h)
    if not inside.any():
        return float("nan")
    return float(mask[ij[inside, 1], ij[inside, 0]].mean())


def _tile(image: np.ndarray, label: str) -> np.ndarray:
    img = image if image.ndim == 3 else cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    h, w = img.shape[:2]
    s = TILE / max(h, w)
    img = cv2.resize(img, (max(1, round(w * s)), max(1, round(h * s))), interpolation=cv2.INTER_NEAREST)
    out = np.full((TILE, TILE, 3), 255, np.uint8)
    out[: img.shape[0], : img.shape[1]] = img
    cv2.putText(out, label, (4, TILE - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 255), 1, cv2.LINE_AA)
    return out


def contact_sheet(rows: list[PreviewRow]) -> np.ndarray:
    """(rows * TILE, 3 * TILE, 3) uint8 BGR."""
    return np.concatenate([np.concatenate(r.tiles, axis=1) for r in rows], axis=0)


def _masks(frame_rgb: np.ndarray, threshold: float, segmenter: LearnedSegmenter | None) -> tuple[np.ndarray, ...]:
    x = torch.from_numpy(frame_rgb).permute(2, 0, 1)[None].float() / 255.0
    color = color_threshold_mask(x, threshold)[0, 0].numpy().astype(bool)
    learned = None if segmenter is None else segmenter(x)[0, 0].numpy().astype(bool)
    return color, learned


def preview_row(
    frame_bgr: np.ndarray, q: np.ndarray, simulator: ArmSimulator, calib: CameraSpec, resolution: int,
    crop: bool, threshold: float, segmenter: LearnedSegmenter | None, points: int,
) -> PreviewRow:
    """One row of the contact sheet for a camera frame (H, W, 3) BGR taken at measured angles ``q`` (n,) rad."""
    if (frame_bgr.shape[1], frame_bgr.shape[0]) != (calib.width, calib.height):
        raise ValueError(
            f"camera gives {frame_bgr.shape[1]}x{frame_bgr.shape[0]} images but camera.calibration is for "
            f"{calib.width}x{calib.height}; set camera.capture_size or calibrate again"
        )
    color, learned = _masks(to_training_frame(frame_bgr, resolution, crop), threshold, segmenter)
    full_color, _ = _masks(np.ascontiguousarray(frame_bgr[:, :, ::-1]), threshold, None)
    uv = silhouette_points(simulator, calib, q, points)
    share = on_mask_share(uv, full_color)
    overlay = frame_bgr.copy()
    ij = np.round(uv).astype(int)
    keep = (ij[:, 0] >= 0) & (ij[:, 0] < overlay.shape[1]) & (ij[:, 1] >= 0) & (ij[:, 1] < overlay.shape[0])
    overlay[ij[keep, 1], ij[keep, 0]] = SILHOUETTE
    overlay = cv2.addWeighted(frame_bgr, 0.4, overlay, 0.6, 0)
    label = "q " + " ".join(f"{v:+.2f}" for v in q)
    learned_img = np.zeros_like(color, np.uint8) if learned is None else learned.astype(np.uint8) * 255
    tiles = [_tile(overlay, f"{label}  on mask {share:.0%}"), _tile(color.astype(np.uint8) * 255, "colour"),
             _tile(learned_img, "learned" if learned is not None else "learned: off")]
    return PreviewRow(q=q, on_mask=share, tiles=tiles)


def run(cfg: DictConfig) -> list[PreviewRow]:
    """The command: move through the preview poses, one contact-sheet row each, write the PNG."""
    out = Path(str(cfg.out))
    if out.suffix.lower() != ".png":
        raise ValueError(f"out = {out}; the contact sheet is a .png file")
    sim = check_source(cfg.source)
    pv = cfg.preview
    if int(pv.poses) < 1:
        raise ValueError(f"preview.poses = {pv.poses}; must be >= 1")
    segmenter = None if pv.segmenter is None else LearnedSegmenter(str(pv.segmenter))
    resolution = int(cfg.record.resolution)
    arm = ArmConfig.from_dict(as_dict(cfg.arm))
    # the silhouette is the arm's own (robot=PATH) with as many joints as servos, checked before the bus opens
    simulator = None if sim else arm_simulator(robot_options(cfg, arm, sim=False), arm, 16)
    bus, camera, is_valid = open_arm(cfg, int(pv.sim_resolution) if sim else resolution, sim)
    simulator = bus.simulator if sim else simulator  # type: ignore[attr-defined]
    calib = camera.calibration
    if calib is None and not sim:
        bus.close()
        raise ValueError("camera.calibration is null; the preview needs the camera YAML of "
                         "python -m hardware.calibrate_camera to draw the silhouette")
    calib = calib or simulator.camera
    rest = np.asarray(bus.config.rest, dtype=np.float64)
    pose_ok = reachable_from_rest(rest, is_valid)
    poses = [rest] + [pose_for_index(int(cfg.record.seed), i, bus.limits, pose_ok) for i in range(int(pv.poses) - 1)]
    crop = bool(cfg.camera.get("crop", True)) and not sim
    rows: list[PreviewRow] = []
    with bus, camera:  # torque off when the block ends, either way (on a failure the bus names what it missed)
        bus.enable_torque()
        for goal in [*poses, rest]:
            bus.move_to(goal, is_valid, via=rest, max_velocity=float(pv.max_velocity))
            q = bus.wait_until_settled()
            if len(rows) == len(poses):
                break  # back at rest
            rows.append(preview_row(camera.read_full(), q, simulator, calib, resolution, crop,
                                    float(pv.mask_threshold), segmenter, int(pv.points)))
            print(f"pose {len(rows)}: q = {np.round(q, 3).tolist()} rad, "
                  f"silhouette on the colour mask {rows[-1].on_mask:.0%}")
    ok, png = cv2.imencode(".png", contact_sheet(rows))
    atomic_write_bytes(out, png.tobytes())
    print(f"{out}: contact sheet of {len(rows)} poses (image + silhouette, colour mask, learned mask)")
    return rows


def main(argv: list[str] | None = None) -> list[PreviewRow] | None:
    return run_command("preview", run, __doc__, argv)


if __name__ == "__main__":
    main()

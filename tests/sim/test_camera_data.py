"""``data.camera=PATH`` in the simulator, in recordings and in the self-model; undistortion of frames."""

import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from hardware.recording import RecordingWriter
from selfmodel.data.frames import calibrated_frames, square_frames, undistort
from selfmodel.data.recorded import RecordedDataModule
from selfmodel.data.sim import SimDataModule
from selfmodel.ffksm.module import FFKSMModule
from selfmodel.segment.color import color_threshold_mask
from sim import ArmSimulator
from sim.camera import CameraSpec
from sim.camera_file import camera_to_mapping, save_camera

ROOT = Path(__file__).resolve().parents[2]
DIST = (-0.28, 0.09, 0.002, -0.003, 0.0)


def distort_image(img: np.ndarray, camera: CameraSpec) -> np.ndarray:
    """The raw sensor image of the ideal image ``img``: every raw pixel samples the ideal image where the
    lens model sends it (OpenCV's undistortPoints inverts the model)."""
    h, w = img.shape[:2]
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    k = camera.opencv_matrix()
    pts = np.stack([u.ravel(), v.ravel()], 1)[:, None, :]
    ideal = cv2.undistortPoints(pts, k, np.asarray(camera.distortion), P=k).reshape(h, w, 2).astype(np.float32)
    return cv2.remap(img, ideal[..., 0], ideal[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


def smooth_pattern(h: int, w: int) -> np.ndarray:
    v, u = np.mgrid[0:h, 0:w] / max(h, w)
    img = np.stack([np.sin(40 * u) * np.cos(30 * v), np.cos(35 * u + 12 * v), np.sin(25 * v + 2)], -1)
    return ((img * 0.5 + 0.5) * 255).astype(np.uint8)


def _calibrated(width=160, height=120, dist=DIST) -> CameraSpec:
    """A 4:3 camera near FFKSM's pose, slightly off-axis, with barrel distortion."""
    base = CameraSpec.look_at((0.98, 0.08, 0.06), target=(0.0, 0.0, 0.02), fovy_deg=40.0, width=width,
                              height=height)
    return base.replace(fx=base.fx * 1.02, cx=base.cx + 1.5, cy=base.cy - 1.0, distortion=dist)


def test_undistortion_restores_an_image_distorted_with_known_coefficients():
    cam = _calibrated()
    ideal = smooth_pattern(cam.height, cam.width)
    raw = distort_image(ideal, cam)
    back = undistort(raw[None], cam)[0]
    inner = (slice(15, -15), slice(20, -20))  # the corners of the ideal image leave the raw image
    before = np.abs(raw.astype(float) - ideal)[inner].mean()
    after = np.abs(back.astype(float) - ideal)[inner].mean()
    assert before > 8 and after < 0.1 * before, (before, after)
    # Without distortion the frames pass through untouched; a frame of the wrong size is refused.
    np.testing.assert_array_equal(undistort(ideal[None], cam.undistorted())[0], ideal)
    with pytest.raises(ValueError, match="do not match the camera's 160x120"):
        undistort(ideal[None, :100], cam)


def test_the_square_mapping_of_frames_is_the_square_camera():
    cam = _calibrated(dist=(0.0,) * 5)
    q = np.array([0.4, 0.3, -0.6, 0.5])
    small = ArmSimulator(resolution=30, camera=cam)
    sq = cam.with_resolution(30)
    assert small.camera == sq and (sq.width, sq.height) == (30, 30)
    # A world point seen at pixel p of the full image is at (p - crop offset) * 30 / 120 of the square one.
    ee = small.end_effector(q)[None].astype(np.float64)
    (u_full, v_full), (u_sq, v_sq) = cam.project(ee)[0][0], sq.project(ee)[0][0]
    assert (u_sq, v_sq) == pytest.approx(((u_full - 20) / 4, v_full / 4))
    frames = np.zeros((1, 120, 160, 3), np.uint8)
    frames[0, :, 20:140] = 200
    out = square_frames(frames, cam, 30)
    assert out.shape == (1, 30, 30, 3) and (out == 200).all()  # exactly the central 120 x 120 kept


def test_a_yaml_equal_to_the_default_renders_the_default_images(tmp_path):
    path = save_camera(CameraSpec(), tmp_path / "ffksm.yaml")
    kw = dict(resolution=32, n_train=2, n_val=1, n_test=1, cache_dir=None, progress=False)
    a, b = SimDataModule(**kw), SimDataModule(camera=str(path), **kw)
    a.setup()
    b.setup()
    assert b.camera == a.camera == CameraSpec().with_resolution(32)
    np.testing.assert_array_equal(a.renders["train"].rgb, b.renders["train"].rgb)
    assert a.render_spec("train") == b.render_spec("train")  # same camera, same cache entry


def test_a_calibrated_yaml_drives_the_simulator_and_the_self_models_rays(tmp_path):
    cam = _calibrated()
    path = save_camera(cam, tmp_path / "cam.yaml", rms_reprojection_px=0.2)
    dm = SimDataModule(resolution=24, n_train=2, n_val=1, n_test=1, cache_dir=None, progress=False, camera=str(path))
    sq = cam.undistorted().with_resolution(24)
    assert dm.camera.intrinsics() == pytest.approx(sq.intrinsics(), abs=1e-9)
    assert dm.camera.position == pytest.approx(cam.position) and not dm.camera.has_distortion
    assert dm.render_spec("train")["camera"] != SimDataModule(resolution=24, cache_dir=None).render_spec("train")[
        "camera"]
    model = FFKSMModule(camera=camera_to_mapping(dm.camera), field=dict(width=8, num_frequencies=2),
                        renderer=dict(num_samples=4, workspace_radius=0.27))
    o, d = sq.rays()
    torch.testing.assert_close(model.ray_origins, o, atol=1e-6, rtol=0)
    torch.testing.assert_close(model.ray_dirs, d, atol=1e-6, rtol=0)
    assert (model.cam.near, model.cam.far) == pytest.approx((cam.near, cam.far))


def _write_recording(path: Path, frames: np.ndarray, q: np.ndarray) -> Path:
    manifest = {"joint_names": ["j0", "j1", "j2", "j3"], "resolution": frames.shape[1], "seed": 0, "source": "sim",
                "white_wall": True}
    with RecordingWriter(path, manifest) as writer:
        for k, (frame, qk) in enumerate(zip(frames, q, strict=True)):
            writer.append(qk, qk, frame, float(k))
    return path


def _mask(frames: np.ndarray) -> np.ndarray:
    return color_threshold_mask(torch.from_numpy(frames).permute(0, 3, 1, 2).float() / 255)[:, 0].bool().numpy()


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / (a | b).sum())


def test_recorded_frames_are_undistorted_with_the_yaml(tmp_path):
    """Frames recorded through a distorting lens (cut to the centred square, as hardware.camera records),
    read with the camera YAML, are the simulator's ideal renders of the same poses again."""
    base = CameraSpec.look_at((0.98, 0.08, 0.06), target=(0.0, 0.12, 0.0), fovy_deg=45.0, width=160, height=120)
    cam = base.replace(fx=base.fx * 1.02, cx=base.cx + 1.5, cy=base.cy - 1.0,
                       distortion=(-0.4, 0.1, 0.002, -0.003, 0.0))
    side = 60
    sim = ArmSimulator(resolution=side, camera=cam.undistorted())  # the arm off-centre, where the lens bends most
    qs = sim.sample_valid_poses(6, rng=3)
    ideal = np.stack([sim.render(q).rgb for q in qs])
    truth = np.stack([sim.render(q).robot_mask for q in qs])
    raw = np.stack([distort_image(f, cam.with_resolution(side)) for f in ideal])
    rec = _write_recording(tmp_path / "rec", raw, qs)
    yaml_path = save_camera(cam, tmp_path / "cam.yaml")
    kw = dict(resolution=side, n_train=4, n_val=1, n_test=1, progress=False)
    plain, calibrated = RecordedDataModule(str(rec), **kw), RecordedDataModule(str(rec), camera=str(yaml_path), **kw)
    plain.setup()
    calibrated.setup()
    assert calibrated.camera.intrinsics() == pytest.approx(cam.undistorted().with_resolution(side).intrinsics())
    assert plain.camera == CameraSpec().with_resolution(side)
    order = np.concatenate([calibrated.split_indices[s] for s in ("train", "val", "test")])
    got = np.concatenate([calibrated.renders[s].robot_mask for s in ("train", "val", "test")])
    kept = np.concatenate([plain.renders[s].robot_mask for s in ("train", "val", "test")])
    np.testing.assert_array_equal(kept, _mask(raw[order]))  # no YAML: the frames as recorded
    # The colour-threshold masks of the undistorted frames are the renders' masks (up to resampled edges).
    assert _iou(got, truth[order]) > 0.95 and _iou(kept, truth[order]) < 0.92
    np.testing.assert_array_equal(got, _mask(calibrated_frames(raw, cam, side))[order])


def test_full_size_frames_are_undistorted_then_cropped():
    cam = _calibrated()
    ideal = smooth_pattern(cam.height, cam.width)
    raw = distort_image(ideal, cam)
    out = calibrated_frames(raw[None], cam, 40)[0]
    want = square_frames(ideal[None], cam, 40)[0]
    assert np.abs(out.astype(float) - want)[4:-4, 4:-4].mean() < 1.5
    with pytest.raises(ValueError, match="fit neither"):
        calibrated_frames(raw[None, :, :150], cam, 40)


def test_a_missing_camera_file_ends_train_py_with_one_line(tmp_path):
    res = subprocess.run(
        [sys.executable, str(ROOT / "train.py"), f"data.camera={tmp_path / 'nope.yaml'}",
         f"hydra.run.dir={tmp_path}"],
        capture_output=True, text=True, cwd=tmp_path, timeout=300,
    )
    assert res.returncode == 2, res.stderr[-2000:]
    assert "data.camera: camera file" in res.stderr and "nope.yaml does not exist" in res.stderr
    assert "Traceback" not in res.stderr

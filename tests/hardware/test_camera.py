import cv2
import numpy as np
import pytest

from hardware.camera import OpenCVCamera, SimCamera, to_training_frame
from hardware.config import ArmConfig
from hardware.sim_arm import SimArmBus


def test_training_frame_crops_the_centre_square_and_converts_to_rgb():
    bgr = np.zeros((48, 64, 3), np.uint8)
    bgr[:, :8] = (0, 0, 255)  # red bars left and right, outside the centre square
    bgr[:, -8:] = (0, 0, 255)
    bgr[:, 8:-8] = (255, 0, 0)  # blue centre 48x48
    out = to_training_frame(bgr, 12)
    assert out.shape == (12, 12, 3) and out.dtype == np.uint8
    np.testing.assert_array_equal(out[..., 2], 255)  # RGB order: blue is the last channel
    np.testing.assert_array_equal(out[..., 0], 0)
    uncropped = to_training_frame(bgr, 16, crop=False)
    assert uncropped[0, 0, 0] == 255  # the red bar survives without the crop


def test_video_file_replay_then_eof(tmp_path):
    path = str(tmp_path / "v.avi")
    writer = cv2.VideoWriter(path, cv2.VideoWriter_fourcc(*"MJPG"), 10, (64, 48))
    assert writer.isOpened()
    for k in range(3):
        writer.write(np.full((48, 64, 3), 60 * (k + 1), np.uint8))
    writer.release()
    with OpenCVCamera(path, resolution=16) as cam:
        frames = [cam.read() for _ in range(3)]
        with pytest.raises(EOFError, match="no more frames"):
            cam.read()
    assert all(f.shape == (16, 16, 3) for f in frames)
    assert [int(round(f.mean() / 60)) for f in frames] == [1, 2, 3]


def test_missing_source_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.avi"):
        OpenCVCamera(str(tmp_path / "nope.avi"))
    with pytest.raises(ValueError, match="resolution"):
        OpenCVCamera(0, resolution=2)


def test_sim_camera_shows_the_arm_where_the_bus_says():
    bus = SimArmBus(ArmConfig(), resolution=32)
    cam = SimCamera(bus)
    a = cam.read()
    bus.enable_torque()
    bus.move_to(np.array([0.0, 1.2, -1.0, 0.5]))
    bus.wait_until_settled()
    b = cam.read()
    assert a.shape == b.shape == (32, 32, 3) and a.dtype == np.uint8
    assert (a != b).any()
    np.testing.assert_array_equal(b, bus.simulator.render(bus._q).rgb)

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from hardware.camera import SimCamera
from hardware.config import ArmConfig
from hardware.record import DEFAULT_CONFIG, load_config, pose_for_index, reachable_from_rest, record
from hardware.recording import RecordingWriter, read_recording
from hardware.sim_arm import SimArmBus

ROOT = Path(__file__).resolve().parents[2]


def _rows(path: Path) -> int:
    try:
        return max(0, (path / "joints.csv").read_text().count("\n") - 1)
    except FileNotFoundError:
        return 0


def _check_complete(path: Path, n: int, seed: int, bus: SimArmBus) -> None:
    rec = read_recording(path)
    assert len(rec) == n
    pose_ok = reachable_from_rest(np.asarray(bus.config.rest), bus.is_valid)
    expected = np.stack([pose_for_index(seed, i, bus.limits, pose_ok) for i in range(n)])
    np.testing.assert_allclose(rec.goal, expected, atol=1e-7)  # same pose sequence, none lost or repeated
    np.testing.assert_allclose(rec.q, rec.goal, atol=bus.config.settle_tol)
    assert rec.load_frames().shape == (n, 32, 32, 3)
    assert np.all(np.diff(rec.timestamp) >= 0)


def test_sim_recording_killed_with_sigkill_resumes_without_lost_or_duplicated_frames(tmp_path):
    out = tmp_path / "rec"
    cmd = [sys.executable, "-m", "hardware.record", "--sim", f"out={out}", "frames=20",
           "progress=false", "record.resolution=32", "record.seed=11", "record.min_frame_interval=0.05"]
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 60
    while _rows(out) < 6 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    killed_at = _rows(out)
    assert 6 <= killed_at < 20, proc.stderr.read().decode()[-2000:]
    done = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "20 frames" in done.stdout and "resumed at" in done.stdout
    arm = ArmConfig.from_dict(load_config(DEFAULT_CONFIG, [])["arm"])
    _check_complete(out, 20, 11, SimArmBus(arm, resolution=32))
    assert len(read_recording(out).manifest["sessions"]) == 2


def test_exception_after_k_frames_then_resume(tmp_path):
    bus = SimArmBus(ArmConfig(), resolution=32)
    manifest = {"joint_names": list(bus.config.joint_names), "resolution": 32, "seed": 4, "source": "sim",
                "arm": bus.config.to_dict()}

    def crash(i):
        if i == 4:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt), RecordingWriter(tmp_path / "r", manifest) as w:
        record(bus, SimCamera(bus), w, 12, seed=4, is_valid=bus.is_valid, progress=False, on_frame=crash)
    assert not bus.torque_on
    assert len(read_recording(tmp_path / "r")) == 5
    with RecordingWriter(tmp_path / "r", manifest) as w:
        summary = record(bus, SimCamera(bus), w, 12, seed=4, is_valid=bus.is_valid, progress=False)
    assert (summary.start, summary.recorded, summary.total, summary.unsettled) == (5, 7, 12, 0)
    assert summary.max_error <= bus.config.settle_tol
    _check_complete(tmp_path / "r", 12, 4, bus)


def test_pose_sequence_is_valid_and_within_limits():
    bus = SimArmBus(ArmConfig(limits=((-1.0, 1.0),) * 4), resolution=32)
    poses = np.stack([pose_for_index(0, i, bus.limits, bus.is_valid) for i in range(30)])
    assert np.all(np.abs(poses) <= 1.0) and all(bus.is_valid(q) for q in poses)
    np.testing.assert_array_equal(poses[7], pose_for_index(0, 7, bus.limits, bus.is_valid))
    assert not np.allclose(poses[7], pose_for_index(1, 7, bus.limits, bus.is_valid))


def test_sim_arm_moves_at_finite_speed_and_only_with_torque():
    bus = SimArmBus(ArmConfig(), resolution=32, speed=2.0)
    bus._send_goals(np.array([1.0, 0.0, 0.0, 0.0]))  # the simulated servos themselves, below the checked path
    bus._sleep(1.0)
    assert bus.read_positions()[0] == 0.0  # torque off: nothing moves
    bus._torque_on()
    bus._sleep(0.25)
    assert abs(bus.read_positions()[0] - 0.5) < 2e-3
    bus._sleep(0.5)
    assert abs(bus.read_positions()[0] - 1.0) < 2e-3
    bus.disable_torque()
    bus.enable_torque()  # holds the measured pose
    np.testing.assert_allclose(bus.goal, [1.0, 0.0, 0.0, 0.0], atol=2e-3)
    with pytest.raises(ValueError, match="joint 1"):
        bus.write_goals(np.array([0.0, 2.0, 0.0, 0.0]))


def test_time_estimate_is_the_profile_time_of_the_pose_sequence():
    from hardware.motion import profile_duration
    from hardware.record import estimate_seconds

    cfg = ArmConfig(max_velocity=1.0, max_acceleration=4.0)
    motion, total = estimate_seconds(cfg, seed=2, n_frames=10, is_valid=None, per_frame_s=0.5, sample=10)
    poses = [np.zeros(4)] + [pose_for_index(2, i, cfg.limits_array) for i in range(10)]
    expected = np.mean([profile_duration(float(np.abs(b - a).max()), 1.0, 4.0)
                        for a, b in zip(poses[:-1], poses[1:], strict=True)])
    assert motion == pytest.approx(expected) and total == pytest.approx(10 * (expected + 0.5))
    slower, _ = estimate_seconds(ArmConfig(max_velocity=0.5, max_acceleration=4.0), 2, 10, None, 0.0, 10)
    assert slower > 1.8 * motion

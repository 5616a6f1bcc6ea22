import json
import warnings

import numpy as np
import pytest

from hardware.camera import SimCamera
from hardware.config import ArmConfig
from hardware.recording import JOINTS, MANIFEST, RecordingWriter, read_recording
from hardware.sim_arm import SimArmBus
from selfmodel.data.recorded import RecordedDataModule
from sim.camera_file import camera_to_mapping


def _manifest(**arm):
    cfg = ArmConfig(**arm)
    return {"joint_names": list(cfg.joint_names), "resolution": 8, "seed": 0, "source": "test",
            "arm": cfg.to_dict(), "camera": {"type": "opencv", "source": 0, "exposure": None}}


def _write(path, n=3, manifest=None, frames=None):
    rng = np.random.default_rng(1)
    with RecordingWriter(path, manifest or _manifest()) as w:
        for i in range(n):
            frame = rng.integers(0, 256, (8, 8, 3), dtype=np.uint8) if frames is None else frames[i]
            w.append(np.full(4, 0.1 * i), np.full(4, 0.1 * i), frame, 1000.0 + i)


@pytest.mark.parametrize(
    ("change", "key"),
    [
        (lambda m: {**m, "arm": {**m["arm"], "offsets": [0, 5, 0, 0]}}, "arm.offsets"),
        (lambda m: {**m, "arm": {**m["arm"], "directions": [1, -1, 1, 1]}}, "arm.directions"),
        (lambda m: {**m, "arm": {**m["arm"], "limits": [[-1.0, 1.0]] * 4}}, "arm.limits"),
        (lambda m: {**m, "arm": {**m["arm"], "ids": [1, 2, 3, 5]}}, "arm.ids"),
        (lambda m: {**m, "joint_names": ["a", "b", "c", "d"]}, "joint_names"),
        (lambda m: {**m, "resolution": 16}, "resolution"),
        (lambda m: {**m, "camera": {**m["camera"], "exposure": 50.0}}, "camera.exposure"),
        (lambda m: {**m, "camera": {**m["camera"], "calibration": {"fx": 600.0}}}, "camera.calibration"),
        (lambda m: {**m, "base_in_mask": True}, "base_in_mask"),  # absent in the stored manifest means false
    ],
)
def test_resume_refuses_any_change_of_calibration_limits_joints_camera_or_resolution(tmp_path, change, key):
    base = _manifest()
    _write(tmp_path / "r", manifest=base)
    new = change(json.loads(json.dumps(base)))
    with pytest.raises(ValueError, match=rf"cannot resume .*: {key}\b.* is .* now but .* in manifest\.json"):
        RecordingWriter(tmp_path / "r", new)
    with RecordingWriter(tmp_path / "r", {**base, "arm": {**base["arm"], "max_velocity": 0.5}}) as w:
        assert len(w) == 3  # a slower arm changes nothing the frames mean


def test_angles_outside_the_limits_and_backwards_timestamps_are_refused_on_read(tmp_path):
    path = tmp_path / "r"
    _write(path)
    good = (path / JOINTS).read_text()
    rows = good.splitlines()
    fields = rows[2].split(",")
    fields[3] = "1000000"
    (path / JOINTS).write_text("\n".join([*rows[:2], ",".join(fields), *rows[3:]]) + "\n")
    with pytest.raises(ValueError, match=r"joints\.csv line 3: measured angle of joint 2 \(elbow\) = 1000000"):
        read_recording(path)
    with pytest.raises(ValueError, match="outside arm.limits"):
        RecordedDataModule(str(path), resolution=8, progress=False)
    fields = rows[3].split(",")
    fields[-1] = "999.5"
    (path / JOINTS).write_text("\n".join([*rows[:3], ",".join(fields)]) + "\n")
    with pytest.raises(ValueError, match=r"line 4: timestamp 999\.500000 is not after"):
        read_recording(path)
    with pytest.raises(ValueError, match="timestamp"):
        RecordedDataModule(str(path), resolution=8, progress=False)
    (path / JOINTS).write_text(good)
    # within the tolerance: an overshoot of 0.03 rad past the limit is a real measurement
    fields = rows[2].split(",")
    fields[1] = str(np.pi / 2 + 0.03)
    (path / JOINTS).write_text("\n".join([*rows[:2], ",".join(fields), *rows[3:]]) + "\n")
    assert len(read_recording(path)) == 3


def test_a_manifest_without_arm_limits_is_checked_against_the_simulated_arm(tmp_path):
    manifest = {k: v for k, v in _manifest().items() if k != "arm"}
    _write(tmp_path / "r", 3, manifest=manifest)
    assert len(read_recording(tmp_path / "r")) == 3
    rows = (tmp_path / "r" / JOINTS).read_text().splitlines()
    fields = rows[1].split(",")
    fields[4] = "1.7"
    (tmp_path / "r" / JOINTS).write_text("\n".join([rows[0], ",".join(fields), *rows[2:]]) + "\n")
    with pytest.raises(ValueError, match=r"line 2: measured angle of joint 3 .* = 1\.7000 rad .*\[-1\.5708, 1\.5708\]"):
        read_recording(tmp_path / "r")


def test_writer_refuses_a_timestamp_that_does_not_increase(tmp_path):
    _write(tmp_path / "r", 2)
    with RecordingWriter(tmp_path / "r", _manifest()) as w, pytest.raises(ValueError, match="not after"):
        w.append(np.zeros(4), np.zeros(4), np.zeros((8, 8, 3), np.uint8), 1001.0)


def test_near_uniform_frames_are_counted_in_a_warning(tmp_path):
    rng = np.random.default_rng(0)
    frames = [rng.integers(0, 256, (8, 8, 3), dtype=np.uint8) for _ in range(6)]
    frames[1] = np.zeros((8, 8, 3), np.uint8)
    frames[2] = np.full((8, 8, 3), 3, np.uint8)
    frames[4] = np.full((8, 8, 3), 255, np.uint8)
    _write(tmp_path / "r", 6, frames=frames)
    expected = r"3 of 6 frames are near-uniform \(2 black, 1 blown out, 0 flat; first .*000001\.png"
    with pytest.warns(UserWarning, match=expected):
        read_recording(tmp_path / "r").load_frames()
    with pytest.warns(UserWarning, match="3 of 6 frames are near-uniform"):
        RecordedDataModule(str(tmp_path / "r"), resolution=8, progress=False).setup()  # data=recorded
    _write(tmp_path / "ok", 2)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        read_recording(tmp_path / "ok").load_frames()


def test_manifest_stores_structured_camera_settings(sim_recording, tmp_path):
    bus = SimArmBus(ArmConfig(), resolution=16)
    info = SimCamera(bus).info()
    assert info["camera"] == camera_to_mapping(bus.simulator.camera)
    assert info["camera"]["fx"] == pytest.approx(8 / np.tan(np.radians(21))) and info["camera"]["cx"] == 7.5
    manifest = {"joint_names": list(bus.config.joint_names), "resolution": 16, "seed": 0, "source": "sim",
                "arm": bus.config.to_dict(), "camera": info}
    with RecordingWriter(tmp_path / "s", manifest):
        pass
    stored = json.loads((tmp_path / "s" / MANIFEST).read_text())
    assert stored["camera"] == json.loads(json.dumps(info))
    assert "CameraSpec(" not in (tmp_path / "s" / MANIFEST).read_text()


def test_selfmodel_does_not_import_the_servo_sdk():
    import subprocess
    import sys

    code = "import sys, selfmodel.data.recorded, hardware.recording; print('dynamixel_sdk' in sys.modules)"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.stdout.strip() == "False", done.stderr


def test_base_in_mask_false_resumes_a_recording_without_the_key_and_a_non_boolean_is_refused(tmp_path):
    base = _manifest()
    _write(tmp_path / "r", manifest=base)
    with RecordingWriter(tmp_path / "r", {**base, "base_in_mask": False}) as w:
        assert len(w) == 3
    stored = json.loads((tmp_path / "r" / MANIFEST).read_text())
    (tmp_path / "r" / MANIFEST).write_text(json.dumps({**stored, "base_in_mask": "yes"}))
    with pytest.raises(ValueError, match=r"manifest\.json has base_in_mask: 'yes'; allowed: true, false"):
        read_recording(tmp_path / "r")

import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from hardware import protocol as p
from hardware.bus import ADDR_PROFILE_VELOCITY, DynamixelBus, ServoFaultError, profile_units
from hardware.cli import StoppedError
from hardware.fake_bus import FakeDynamixelBus
from hardware.reboot import main as reboot_main
from hardware.record import record
from hardware.recording import RecordingWriter, read_recording

from .conftest import ConstantCamera

ROOT = Path(__file__).resolve().parents[2]


def _files(path: Path) -> dict[str, bytes]:
    return {str(f.relative_to(path)): f.read_bytes() for f in sorted(path.rglob("*")) if f.is_file()
            and f.name != "manifest.json"}


def _writer(tmp_path, cfg):
    manifest = {"joint_names": list(cfg.joint_names), "resolution": 16, "seed": 1, "source": "dynamixel",
                "arm": cfg.to_dict()}
    return RecordingWriter(tmp_path / "r", manifest)


def test_overload_mid_recording_stops_names_the_servo_and_keeps_earlier_frames(fake, arm_config, tmp_path):
    snapshots = []
    path = tmp_path / "r"
    bus = DynamixelBus(arm_config)
    fake.inject_fault(3, p.HW_OVERLOAD, after_goal_writes=25)  # during the second or third move
    with pytest.raises(StoppedError) as info, _writer(tmp_path, arm_config) as w:
        record(bus, ConstantCamera(), w, 8, seed=1, progress=False,
               on_frame=lambda i: snapshots.append(_files(path)))
    stopped = time.monotonic()
    message = str(info.value)
    assert "\n" not in message
    assert "ID 3 (elbow)" in message and "overload" in message and "power-cycle" in message
    assert "hardware.reboot ids=[3]" in message
    assert stopped - fake.servo(3).fault_time < arm_config.settle_timeout  # within one settle timeout
    assert fake.torque() == [False] * 4
    kept = len(snapshots)
    assert 1 <= kept < 8 and f"{kept} frames kept" in message
    assert _files(path) == snapshots[-1]  # every earlier frame and row byte-identical, nothing added
    assert len(read_recording(path)) == kept
    bus.close()


def test_fault_seen_only_in_address_70_after_a_settle_timeout(fake, arm_config, tmp_path):
    fake.alert_bit = False  # a bus whose status packets do not carry the alert bit
    bus = DynamixelBus(arm_config)
    fake.inject_fault(2, p.HW_OVERHEATING | p.HW_INPUT_VOLTAGE, after_goal_writes=3)
    t0 = time.monotonic()
    with pytest.raises(StoppedError, match=r"ID 2 \(shoulder\).*input voltage.*overheating"), \
            _writer(tmp_path, arm_config) as w:
        record(bus, ConstantCamera(), w, 4, seed=1, progress=False)
    assert time.monotonic() - t0 < 2 * arm_config.settle_timeout + 1.0
    assert len(read_recording(tmp_path / "r")) == 0
    bus.close()


def test_unsettled_frame_is_not_recorded_unless_asked(fake, arm_config, tmp_path):
    import dataclasses

    cfg = dataclasses.replace(arm_config, settle_timeout=0.2)
    bus = DynamixelBus(cfg)
    fake.servo(4).droop = 40  # the wrist stops 0.06 rad short of every goal: no fault, it just does not get there
    with pytest.raises(StoppedError, match=r"stopped at frame 0 \(0 frames kept.*joint 3 \(wrist\).*allow_unsettled"), \
            _writer(tmp_path, cfg) as w:
        record(bus, ConstantCamera(), w, 3, seed=1, progress=False)
    assert fake.torque() == [False] * 4
    with _writer(tmp_path, cfg) as w, pytest.warns(UserWarning, match="rest pose"):
        summary = record(bus, ConstantCamera(), w, 2, seed=1, progress=False, allow_unsettled=True)
    assert summary.recorded == 2 and summary.unsettled >= 2
    bus.close()


def test_stuck_joint_stops_the_recording_even_with_unsettled_frames_allowed(fake, arm_config, tmp_path):
    bus = DynamixelBus(arm_config)
    fake.servo(4).speed = 0.0  # the wrist does not move at all, and says nothing
    with pytest.raises(StoppedError, match=r"stopped at frame 0 \(0 frames kept, torque off\): servo ID 4 \(wrist\) "
                                           r"does not follow its goal"), _writer(tmp_path, arm_config) as w:
        record(bus, ConstantCamera(), w, 2, seed=1, progress=False, allow_unsettled=True)
    assert fake.torque() == [False] * 4
    bus.close()


def test_torque_off_reply_with_the_alert_bit_is_not_a_failed_write(fake, arm_config):
    with DynamixelBus(arm_config) as bus:
        bus.enable_torque()
        fake.inject_fault(1, p.HW_ELECTRICAL_SHOCK)
        bus.disable_torque()  # must not raise
        assert fake.torque() == [False] * 4
        with pytest.raises(ServoFaultError, match=r"ID 1 \(base_yaw\).*electrical shock"):
            bus.read_positions()
    assert fake.torque() == [False] * 4


def test_fault_at_connect_is_refused_before_any_motion_and_reboot_clears_it(fake, arm_config):
    fake.inject_fault(4, p.HW_ENCODER)
    with pytest.raises(ServoFaultError, match=r"ID 4 \(wrist\).*encoder"):
        DynamixelBus(arm_config)
    assert not any(pk.instruction == p.INST_SYNC_WRITE for pk in fake.packets)
    with DynamixelBus(arm_config, check=False) as bus:
        bus.reboot([4])
        assert bus.hardware_error(4) == 0
    assert fake.servo(4).get(ADDR_PROFILE_VELOCITY, 4) == profile_units(arm_config.max_velocity,
                                                                        arm_config.max_acceleration)[0]
    with DynamixelBus(arm_config) as bus:  # connects again
        bus.enable_torque()
        bus.move_to(np.array([0.1, 0.0, 0.0, 0.0]))


def test_reboot_command(fake, arm_config, capsys):
    fake.inject_fault(2, p.HW_OVERLOAD)
    assert reboot_main([f"arm.port={fake.port}", "arm.baudrate=1000000", "ids=[2]"]) == [2]
    assert "ID 2: rebooted" in capsys.readouterr().out
    assert fake.servo(2).hardware_error == 0


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["out=/tmp/x", "frames=3", "arm.port=/dev/ttyNOPE"], "arm.port: serial port /dev/ttyNOPE does not exist"),
        (["frames=3"], "out"),
        (["out=/tmp/x", "frames=3", "arm.nope=1"], "arm.nope"),
        (["out=/tmp/x", "frames=3", "arm.max_velocity=50"], "arm.max_velocity = 50"),
    ],
)
def test_record_errors_are_one_line_exit_2(args, expected):
    done = subprocess.run([sys.executable, "-m", "hardware.record", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and expected in lines[0], done.stderr


def test_fault_without_alert_bit_during_a_long_move_is_caught_within_one_settle_timeout(fake, arm_config):
    import dataclasses

    cfg = dataclasses.replace(arm_config, max_velocity=1.0, max_acceleration=10.0)
    fake.alert_bit = False
    with DynamixelBus(cfg) as bus:
        bus.enable_torque()
        fake.inject_fault(1, p.HW_OVERLOAD, after_goal_writes=5)
        with pytest.raises(ServoFaultError, match=r"ID 1 \(base_yaw\).*overload"):
            bus.move_to(np.array([1.4, 0.0, 0.0, 0.0]))  # 1.5 s of motion
        assert time.monotonic() - fake.servo(1).fault_time < cfg.settle_timeout


def test_record_command_stops_on_a_fault_with_one_line(tmp_path):
    import cv2

    video = str(tmp_path / "v.avi")
    writer = cv2.VideoWriter(video, cv2.VideoWriter_fourcc(*"MJPG"), 10, (64, 48))
    rng = np.random.default_rng(0)
    for _ in range(12):
        writer.write(rng.integers(0, 256, (48, 64, 3), dtype=np.uint8))
    writer.release()
    out = tmp_path / "rec"
    with FakeDynamixelBus() as fake:
        fake.inject_fault(2, p.HW_OVERHEATING, after_goal_writes=40)
        done = subprocess.run(
            [sys.executable, "-m", "hardware.record", f"out={out}", "frames=8", "progress=false",
             f"arm.port={fake.port}", "arm.baudrate=1000000", "arm.max_velocity=8", "arm.max_acceleration=80",
             f"camera.source={video}", "record.resolution=16", "record.validity=none", "record.settle_delay=0"],
            cwd=ROOT, capture_output=True, text=True, timeout=120,
        )
        torque = fake.torque()
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "ID 2 (shoulder) shut down: overheating" in lines[0], done.stderr
    assert torque == [False] * 4
    kept = len(read_recording(out))
    assert 1 <= kept < 8 and f"({kept} frames kept" in lines[0]

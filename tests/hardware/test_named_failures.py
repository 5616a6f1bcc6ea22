"""Every bus failure is one line naming the servo ID, its joint and what to do, with torque off tried on every
servo and the unreachable ones named: dead servos, bad CRCs, lost replies, refusing error numbers, two faults
of one sync read at once, and a serial port that disappears (``termios.error``, ``OSError``), on the fake
Protocol 2.0 bus with the unmodified SDK."""

import errno
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hardware import protocol as p
from hardware.bus import DynamixelBus
from hardware.cli import StoppedError
from hardware.config import ArmConfig
from hardware.fake_bus import FakeDynamixelBus
from hardware.record import record
from hardware.recording import RecordingWriter, read_recording
from hardware.servo import BusError

from .conftest import ConstantCamera, torque_writes

ROOT = Path(__file__).resolve().parents[2]
NAMES = {1: "base_yaw", 2: "shoulder", 3: "elbow", 4: "wrist"}


def _writer(path: Path, cfg: ArmConfig) -> RecordingWriter:
    manifest = {"joint_names": list(cfg.joint_names), "resolution": 16, "seed": 1, "source": "dynamixel",
                "arm": cfg.to_dict()}
    return RecordingWriter(path, manifest)


def _stopped_recording(fake, cfg, path, at_frame, inject, frames=5) -> tuple[str, int]:
    """Record until ``inject(fake)`` runs after frame ``at_frame``; the stop line and the first packet after."""
    mark = []

    def on_frame(i):
        if i == at_frame:
            mark.append(len(fake.packets))
            inject(fake)

    with pytest.raises(StoppedError) as info, DynamixelBus(cfg) as bus, _writer(path, cfg) as w:
        record(bus, ConstantCamera(), w, frames, seed=1, progress=False, on_frame=on_frame)
    message = str(info.value)
    assert "\n" not in message
    kept = len(read_recording(path))
    assert kept == at_frame + 1 and f"({kept} frames kept" in message
    return message, mark[0]


def _torque_part(message: str) -> str:
    return message[message.index("torque off"):] if "torque off" in message else ""


@pytest.mark.parametrize("dead", [3, 1])
def test_dead_servo_mid_recording_is_named_and_the_others_are_turned_off(fake, arm_config, tmp_path, dead):
    message, mark = _stopped_recording(fake, arm_config, tmp_path / "r", 1, lambda f: f.kill(dead))
    assert f"servo ID {dead} ({NAMES[dead]}): no reply" in message and "What to do" in message
    assert f"ID {dead} ({NAMES[dead]})" in _torque_part(message)  # named as unreachable
    assert set(torque_writes(fake, 0, mark)) == {1, 2, 3, 4}  # torque off tried on every servo
    assert [t for i, t in zip((1, 2, 3, 4), fake.torque(), strict=True) if i != dead] == [False] * 3


def test_dead_servo_that_silences_the_servos_after_it_in_a_sync_read_is_the_only_one_named(fake, arm_config):
    fake.sync_read_waits = True
    with pytest.raises(BusError) as info, DynamixelBus(arm_config) as bus:
        bus.enable_torque()
        fake.kill(2)  # ID 3 and ID 4 answer a Sync Read only after ID 2
        bus.read_positions()
    message = str(info.value)
    assert message.startswith("servo ID 2 (shoulder): no reply to sync read present position after 3 attempts")
    assert "ID 3 (elbow)" not in message.split("; torque off")[0] and "ID 4" not in message.split("; torque off")[0]
    assert "torque off failed on ID 2 (shoulder) (no reply)" in message


@pytest.mark.parametrize("dead", [2, 4])
def test_dead_servo_at_connect_is_named_with_what_to_do(fake, arm_config, dead):
    fake.kill(dead)
    with pytest.raises(BusError) as info:
        DynamixelBus(arm_config)
    message = str(info.value)
    assert f"servo ID {dead} ({NAMES[dead]}): no reply to ping" in message and "What to do" in message
    assert "\n" not in message
    assert set(torque_writes(fake, 0)) == {1, 2, 3, 4}


def test_servo_that_dies_at_torque_on_is_named(fake, arm_config):
    with pytest.raises(BusError) as info, DynamixelBus(arm_config) as bus:
        fake.kill(4)
        bus.enable_torque()
    message = str(info.value)
    assert re.search(r"servo ID 4 \(wrist\): no reply .*What to do", message) and "\n" not in message
    assert "ID 4 (wrist)" in _torque_part(message)
    assert fake.torque()[:3] == [False] * 3


@pytest.mark.parametrize("bad", [2, 4])
def test_bad_crc_on_every_reply_is_named(fake, arm_config, tmp_path, bad):
    message, mark = _stopped_recording(fake, arm_config, tmp_path / "r", 0, lambda f: f.corrupt(bad))
    assert f"servo ID {bad} ({NAMES[bad]})" in message and "CRC" in message and "What to do" in message
    assert f"ID {bad} ({NAMES[bad]})" in _torque_part(message)  # its torque-off is not confirmed
    assert set(torque_writes(fake, 0, mark)) == {1, 2, 3, 4}


def test_bad_crc_at_connect_is_named(fake, arm_config):
    fake.corrupt(3)
    with pytest.raises(BusError, match=r"servo ID 3 \(elbow\): every reply to ping .*CRC.*What to do"):
        DynamixelBus(arm_config)


def test_eight_lost_replies_of_one_servo_are_named(fake, arm_config, tmp_path):
    message, _ = _stopped_recording(fake, arm_config, tmp_path / "r", 1, lambda f: f.drop_next(8, dxl_id=4))
    assert "servo ID 4 (wrist): no reply" in message and "What to do" in message


def test_eight_lost_replies_spread_over_the_bus_are_retried(fake, arm_config, tmp_path):
    def on_frame(i):
        if i == 0:
            fake.drop_next(8)

    with DynamixelBus(arm_config) as bus, _writer(tmp_path / "r", arm_config) as w:
        summary = record(bus, ConstantCamera(), w, 3, seed=1, progress=False, on_frame=on_frame)
    assert summary.recorded == 3


@pytest.mark.parametrize(("first", "second", "expected"), [
    (lambda f: f.inject_fault(2, p.HW_OVERLOAD), lambda f: f.kill(3),
     (r"servo ID 2 \(shoulder\) shut down: overload", r"servo ID 3 \(elbow\): no reply")),
    (lambda f: f.inject_fault(4, p.HW_OVERHEATING), lambda f: f.corrupt(1),
     (r"servo ID 4 \(wrist\) shut down: overheating", r"servo ID 1 \(base_yaw\): every reply .*CRC")),
])
def test_two_faults_at_once_are_both_reported(fake, arm_config, tmp_path, first, second, expected):
    message, _ = _stopped_recording(fake, arm_config, tmp_path / "r", 1, lambda f: (first(f), second(f)))
    for pattern in expected:
        assert re.search(pattern, message), (pattern, message)


def test_faults_seen_only_in_address_70_are_all_reported(fake, arm_config):
    fake.alert_bit = False
    with DynamixelBus(arm_config) as bus:
        fake.inject_fault(1, p.HW_INPUT_VOLTAGE)
        fake.inject_fault(3, p.HW_ENCODER)
        with pytest.raises(BusError) as info:
            bus.check_faults()
    assert "servo ID 1 (base_yaw) shut down: input voltage" in str(info.value)
    assert "servo ID 3 (elbow) shut down: motor encoder" in str(info.value)


@pytest.mark.parametrize(("dxl_id", "error", "words"), [
    (2, p.ERR_DATA_RANGE, "data range"),
    (4, p.ERR_INSTRUCTION, "instruction"),
])
def test_error_number_in_a_reply_names_the_joint_and_what_to_do(fake, arm_config, tmp_path, dxl_id, error, words):
    message, _ = _stopped_recording(fake, arm_config, tmp_path / "r", 0,
                                    lambda f: f.error_next(dxl_id, error, n=-1))
    assert f"servo ID {dxl_id} ({NAMES[dxl_id]})" in message and words in message.lower()
    assert "What to do" in message


def test_error_number_on_a_single_write_names_the_joint(fake, arm_config):
    with pytest.raises(BusError) as info, DynamixelBus(arm_config) as bus:
        bus.enable_torque()
        fake.error_next(3, p.ERR_ACCESS, n=-1)
        bus.reboot([3])
    message = str(info.value)
    assert "servo ID 3 (elbow) refused reboot: access error" in message and "What to do" in message
    assert "ID 3 (elbow) (access error)" in _torque_part(message)  # its torque-off is refused too


def test_one_error_number_is_retried(fake, arm_config, tmp_path):
    def on_frame(i):
        if i == 0:
            fake.error_next(1, p.ERR_DATA_RANGE, n=1)

    with DynamixelBus(arm_config) as bus, _writer(tmp_path / "r", arm_config) as w:
        assert record(bus, ConstantCamera(), w, 2, seed=1, progress=False, on_frame=on_frame).recorded == 2


@pytest.mark.parametrize("after", [60, 97])
def test_vanished_port_mid_recording_names_every_unreachable_servo(fake, arm_config, tmp_path, after):
    bus = DynamixelBus(arm_config)
    with pytest.raises(StoppedError) as info, bus, _writer(tmp_path / "r", arm_config) as w:
        bus.enable_torque()
        fake.vanish(after_packets=after)
        record(bus, ConstantCamera(), w, 20, seed=1, progress=False)
    message = str(info.value)
    assert "\n" not in message and "serial port" in message
    torque = _torque_part(message)
    assert all(f"ID {i} ({NAMES[i]})" in torque for i in NAMES), message
    assert "power the arm down" in torque


def test_serial_layer_oserror_is_a_lost_port_too(fake, arm_config):
    def broken(packet):
        raise OSError(errno.EIO, "Input/output error")

    with pytest.raises(BusError) as info, DynamixelBus(arm_config) as bus:
        bus.enable_torque()
        bus._port.writePort = broken
        bus.move_to(np.array([0.3, 0.0, 0.0, 0.0]))
    message = str(info.value)
    assert "serial port" in message and "OSError" in message and "\n" not in message
    assert all(f"ID {i} ({NAMES[i]})" in _torque_part(message) for i in NAMES)


def test_record_command_with_a_vanished_port_is_one_line_and_exit_2(tmp_path):
    import cv2

    video = str(tmp_path / "v.avi")
    writer = cv2.VideoWriter(video, cv2.VideoWriter_fourcc(*"MJPG"), 10, (64, 48))
    for _ in range(12):
        writer.write(np.full((48, 64, 3), 100, np.uint8))
    writer.release()
    out = tmp_path / "rec"
    with FakeDynamixelBus() as fake:
        fake.vanish(after_packets=150)
        done = subprocess.run(
            [sys.executable, "-m", "hardware.record", f"out={out}", "frames=8", "progress=false",
             f"arm.port={fake.port}", "arm.baudrate=1000000", "arm.max_velocity=8", "arm.max_acceleration=80",
             f"camera.source={video}", "record.resolution=16", "record.validity=none", "record.settle_delay=0"],
            cwd=ROOT, capture_output=True, text=True, timeout=120,
        )
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "serial port" in lines[0], done.stderr
    assert all(f"ID {i} ({NAMES[i]})" in _torque_part(lines[0]) for i in NAMES), lines[0]

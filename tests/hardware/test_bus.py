import math
import time

import numpy as np
import pytest

from hardware import protocol as p
from hardware.bus import ADDR_OPERATING_MODE, BusError, DynamixelBus
from hardware.config import ArmConfig
from hardware.fake_bus import FakeDynamixelBus
from hardware.record import record
from hardware.recording import RecordingWriter, read_recording

from .conftest import ConstantCamera


def test_torque_on_then_off_on_close(fake, arm_config):
    with DynamixelBus(arm_config) as bus:
        assert fake.torque() == [False] * 4
        bus.enable_torque()
        assert fake.torque() == [True] * 4
        bus.disable_torque()
        assert fake.torque() == [False] * 4
        bus.enable_torque()
    assert fake.torque() == [False] * 4


def test_sync_write_then_sync_read_returns_the_goals(fake, arm_config):
    goals = np.array([0.5, -1.2, 1.4, -0.3])
    with DynamixelBus(arm_config) as bus:
        bus.enable_torque()
        bus.move_to(goals)
        q = bus.wait_until_settled(tol=2 * math.pi / 4096, timeout=1.0)
        np.testing.assert_allclose(q, goals, atol=2 * math.pi / 4096)  # within one tick
        np.testing.assert_allclose(bus.read_positions(), q)
        assert [fake.servo(i).get(116, 4) for i in (1, 2, 3, 4)] == arm_config.to_ticks(goals)
        assert not bus.read_moving().any()


def test_calibration_offsets_and_directions(fake):
    cfg = ArmConfig(port=fake.port, baudrate=1_000_000, offsets=(100, 0, -50, 0), directions=(1, -1, 1, -1))
    goals = np.array([0.2, 0.3, -0.4, 0.5])
    assert cfg.to_ticks(goals)[0] == 2048 + 100 + round(0.2 * 4096 / (2 * math.pi))
    assert cfg.to_ticks(goals)[1] == 2048 - round(0.3 * 4096 / (2 * math.pi))
    with DynamixelBus(cfg) as bus:
        bus.enable_torque()
        bus.move_to(goals)
        q = bus.wait_until_settled(tol=2 * math.pi / 4096)
        np.testing.assert_allclose(q, goals, atol=2 * math.pi / 4096)


def test_goal_outside_limits_or_off_the_path_is_refused_before_anything_is_sent(fake, arm_config):
    with DynamixelBus(arm_config) as bus:
        with pytest.raises(ValueError, match="no goal is held"):
            bus.write_goals(np.zeros(4))  # torque off: no path to step along
        bus.enable_torque()
        sent = len(fake.packets)
        with pytest.raises(ValueError, match=r"joint 2 \(elbow\) = 1\.6000 rad .* \[-1\.5708, 1\.5708\]"):
            bus.write_goals(np.array([0.0, 0.0, 1.6, 0.0]))
        with pytest.raises(ValueError, match="joint 0"):
            bus.write_goals(np.array([np.nan, 0.0, 0.0, 0.0]))
        with pytest.raises(ValueError, match="shape"):
            bus.write_goals(np.zeros(3))
        with pytest.raises(ValueError, match=r"joint 1 \(shoulder\) = 0\.5000 rad is 0\.5000 rad from the goal before"):
            bus.write_goals(np.array([0.0, 0.5, 0.0, 0.0]))  # inside the limits, but a jump
        assert len(fake.packets) == sent
        np.testing.assert_array_equal(bus.goal, 0.0)  # still holding where torque went on
        step = arm_config.max_velocity * arm_config.command_period
        bus.write_goals(np.array([0.0, step, 0.0, 0.0]))  # one step along a path
        bus.read_positions()  # a round trip: the fake has seen the sync write before it answers
        assert fake.servo(2).get(116, 4) == arm_config.to_ticks(np.array([0.0, step, 0.0, 0.0]))[1]


def test_limits_that_leave_the_tick_range_are_refused():
    with pytest.raises(ValueError, match=r"arm.limits\[0\]"):
        ArmConfig(offsets=(2000, 0, 0, 0), limits=((-1.0, 3.0),) + ((-1.0, 1.0),) * 3)


def test_silent_bus_times_out_in_bounded_time(fake, arm_config):
    with DynamixelBus(arm_config) as bus:
        fake.silent = True
        t0 = time.monotonic()
        with pytest.raises(BusError, match=r"servos ID 1 \(base_yaw\), ID 2 \(shoulder\), ID 3 \(elbow\), ID 4 "
                                           r"\(wrist\): no reply to sync read present position after 3 attempts"):
            bus.read_positions()
        assert time.monotonic() - t0 < 2.0
        fake.silent = False
    fake.silent = True
    t0 = time.monotonic()
    with pytest.raises(BusError, match=r"servo ID 1 \(base_yaw\): no reply to ping after 3 attempts.*torque off "
                                       r"failed on every servo: ID 1 \(base_yaw\), ID 2"):
        DynamixelBus(arm_config)  # torque-off is tried on every servo, in bounded time too
    assert time.monotonic() - t0 < 2.0


def test_corrupted_reply_is_retried(fake, arm_config):
    with DynamixelBus(arm_config) as bus:
        sync_reads = lambda: sum(pk.instruction == p.INST_SYNC_READ for pk in fake.packets)  # noqa: E731
        before = sync_reads()
        fake.corrupt_next(1)
        q = bus.read_positions()
        assert sync_reads() - before == 2
        np.testing.assert_allclose(q, 0.0, atol=1e-12)
        fake.corrupt_next(100)
        with pytest.raises(BusError, match=r"servos ID 1 .* ID 4 \(wrist\): every reply to sync read present "
                                           r"position was corrupt .* in 3 attempts"):
            bus.read_positions()
        fake.corrupt_next(0)


def test_torque_off_after_an_exception_in_the_with_block(fake, arm_config):
    with pytest.raises(RuntimeError, match="boom"), DynamixelBus(arm_config) as bus:
        bus.enable_torque()
        raise RuntimeError("boom")
    assert fake.torque() == [False] * 4


def test_torque_off_after_an_exception_inside_a_recording(fake, arm_config, tmp_path):
    def crash(i):
        if i == 2:
            raise RuntimeError("camera unplugged")

    names = list(arm_config.joint_names)
    manifest = {"joint_names": names, "resolution": 16, "seed": 1, "source": "dynamixel",
                "arm": arm_config.to_dict()}
    bus = DynamixelBus(arm_config)
    writer = RecordingWriter(tmp_path / "r", manifest)
    with pytest.raises(RuntimeError, match="camera unplugged"), writer as w:
        record(bus, ConstantCamera(), w, 10, seed=1, progress=False, on_frame=crash)
    assert fake.torque() == [False] * 4
    rec = read_recording(tmp_path / "r")
    assert len(rec) == 3
    np.testing.assert_allclose(rec.q, rec.goal, atol=arm_config.settle_tol)
    bus.close()


def test_wrong_model_is_refused_and_mode_is_set(arm_config, fake):
    fake.servo(3)._put(ADDR_OPERATING_MODE, 1, 1)  # velocity mode
    with DynamixelBus(arm_config):
        assert fake.servo(3).get(ADDR_OPERATING_MODE, 1) == 3
    with FakeDynamixelBus(ids=(1, 2, 3, 4)) as other:
        other.servo(2)._put(0, 2, 1190)
        cfg = ArmConfig(port=other.port, baudrate=1_000_000)
        with pytest.raises(BusError, match="ID 2 is model 1190"):
            DynamixelBus(cfg)


def test_missing_port_is_a_clear_error():
    with pytest.raises(FileNotFoundError, match="/dev/ttyNOPE"):
        DynamixelBus(ArmConfig(port="/dev/ttyNOPE"))


def test_calibrate_reads_the_offsets_of_the_zero_pose():
    from hardware.calibrate import measure_offsets

    with FakeDynamixelBus(positions=(2148, 2048, 1998, 3072)) as other:
        cfg = ArmConfig(port=other.port, baudrate=1_000_000, offsets=(7, 7, 7, 7), directions=(-1, 1, 1, 1))
        assert measure_offsets(cfg) == [100, 0, -50, 1024]
        assert other.torque() == [False] * 4


def test_latency_timer_is_read_from_sysfs(tmp_path):
    from hardware.bus import latency_timer_ms

    (tmp_path / "ttyUSB7").mkdir()
    (tmp_path / "ttyUSB7" / "latency_timer").write_text("16\n")
    assert latency_timer_ms("/dev/ttyUSB7", sysfs=tmp_path) == 16
    assert latency_timer_ms("/dev/ttyUSB8", sysfs=tmp_path) is None

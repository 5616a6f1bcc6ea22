"""Goals on the wire come only from the checked path, and position reads are believed only once plausible.

On the fake Protocol 2.0 bus: encoder glitches at every site that reads Present Position (found by running a
recording and logging the call chain of every read), a servo outside its limits at torque-on, a silent stall
mid-move and mid-recording, and the value a recording stores."""

import dataclasses
import math
import traceback
from pathlib import Path

import numpy as np
import pytest

from hardware import protocol as p
from hardware.bus import DynamixelBus
from hardware.calibrate import measure_offsets
from hardware.cli import StoppedError
from hardware.config import ArmConfig
from hardware.fake_bus import FakeDynamixelBus
from hardware.record import pose_for_index, record
from hardware.recording import RecordingWriter, read_recording
from hardware.servo import BusError

from .conftest import TICK, ConstantCamera, assert_goals_on_the_checked_path, torque_writes, wire_goals

HARDWARE = Path(__file__).resolve().parents[2] / "hardware"
GLITCH = 1304  # ticks: 2 rad, the encoder glitch of the report


def _config(fake: FakeDynamixelBus, **kw) -> ArmConfig:
    base = {"port": fake.port, "baudrate": 1_000_000, "retries": 2, "settle_timeout": 1.0, "max_velocity": 8.0,
            "max_acceleration": 80.0}
    return ArmConfig(**{**base, **kw})


def _writer(path: Path, cfg: ArmConfig) -> RecordingWriter:
    manifest = {"joint_names": list(cfg.joint_names), "resolution": 16, "seed": 1, "source": "dynamixel",
                "arm": cfg.to_dict()}
    return RecordingWriter(path, manifest)


def _call_site() -> tuple[str, ...]:
    """The chain of hardware.* frames (module:function:line) that called the bus's position read."""
    frames = traceback.extract_stack()[:-2]
    return tuple(f"{Path(f.filename).stem}:{f.name}:{f.lineno}" for f in frames
                 if Path(f.filename).parent == HARDWARE and Path(f.filename).stem != "fake_bus")


def _spy_reads(bus: DynamixelBus, before=None) -> list[tuple[str, ...]]:
    """Log the call site of every ``read_positions`` of ``bus``; ``before(site)`` runs just before each read."""
    sites: list[tuple[str, ...]] = []
    original = bus.read_positions

    def spy() -> np.ndarray:
        sites.append(_call_site())
        if before is not None:
            before(sites[-1])
        return original()

    bus.read_positions = spy  # type: ignore[method-assign]
    return sites


def _record_one_frame(fake, cfg, path, before=None):
    bus = DynamixelBus(cfg)
    sites = _spy_reads(bus, before)
    with _writer(path, cfg) as w:
        summary = record(bus, ConstantCamera(), w, 1, seed=3, settle_delay=0.02, progress=False)
    bus.close()
    return summary, sites


def test_glitch_on_the_torque_on_read_puts_no_goal_off_the_servo(fake, arm_config):
    fake.glitch(1, -GLITCH)  # the base's first read, at connect (its limits check), is 2 rad off
    with DynamixelBus(arm_config) as bus:
        fake.glitch(2, GLITCH)  # and the shoulder's first read at torque-on
        bus.enable_torque()
        assert fake.servo(2).get(116, 4) == 2048  # it holds where it is
        bus.move_to(np.array([0.2, -0.2, 0.1, 0.0]))
    assert_goals_on_the_checked_path(fake, arm_config)


def test_glitch_inside_the_limits_on_the_torque_on_read_is_read_again(fake, arm_config):
    fake.glitch(4, -700)  # 1.07 rad off, inside the limits
    fake.glitch(4, 450, after_reads=1)  # and the read after it 0.69 rad off the other way
    with DynamixelBus(arm_config) as bus:
        bus.enable_torque()
        assert [fake.servo(i).get(116, 4) for i in (1, 2, 3, 4)] == [2048] * 4
    assert_goals_on_the_checked_path(fake, arm_config)


def test_a_persistent_glitch_is_a_named_fault_and_nothing_moves(fake, arm_config):
    for k in range(30):  # every read of the elbow is wrong, each one differently
        fake.glitch(3, (GLITCH, -600, 900)[k % 3], after_reads=k)
    with pytest.raises(BusError) as info, DynamixelBus(arm_config) as bus:  # refused at connect already
        bus.enable_torque()
    message = str(info.value)
    assert "servo ID 3 (elbow): implausible Present Position reads" in message and "What to do" in message
    assert "\n" not in message
    assert len(wire_goals(fake, arm_config.ids)) == 0 and torque_writes(fake, 1) == []


@pytest.mark.parametrize(("dxl_id", "eeprom_max", "position", "limits"), [
    (3, 3000, 3300, ((-1.0, 1.0),) * 4),  # outside the servo's EEPROM limits (and arm.limits)
    (1, 4095, 2900, ((-1.0, 1.0),) * 4),  # inside the EEPROM limits, outside arm.limits
])
def test_a_servo_outside_its_limits_is_refused_before_any_goal_or_torque(dxl_id, eeprom_max, position, limits):
    with FakeDynamixelBus(positions=[position if i == dxl_id else 2048 for i in (1, 2, 3, 4)]) as fake:
        fake.servo(dxl_id)._put(48, 4, eeprom_max)
        cfg = _config(fake, limits=limits)
        name = cfg.joint_names[cfg.ids.index(dxl_id)]
        with pytest.raises(BusError) as info, DynamixelBus(cfg) as bus:
            bus.enable_torque()
        message = str(info.value)
        assert f"servo ID {dxl_id} ({name})" in message and "outside" in message and "by hand" in message
        assert len(wire_goals(fake, cfg.ids)) == 0 and torque_writes(fake, 1) == []
        assert fake.torque() == [False] * 4


@pytest.mark.parametrize(("dxl_id", "after", "following_error"), [(2, 5, 0.3), (4, 12, 0.15)])
def test_silent_stall_mid_move_stops_before_the_lag_exceeds_the_limit(dxl_id, after, following_error):
    with FakeDynamixelBus() as fake:
        cfg = _config(fake, max_velocity=1.5, max_acceleration=6.0, following_error=following_error)
        name = cfg.joint_names[cfg.ids.index(dxl_id)]
        with DynamixelBus(cfg) as bus:
            bus.enable_torque()
            fake.stall(dxl_id, after_goal_writes=after)
            with pytest.raises(BusError) as info:
                bus.move_to(np.array([1.2, -1.2, 1.2, -1.2]))  # about 1 s at 1.5 rad/s
            message = str(info.value)
            assert f"servo ID {dxl_id} ({name}) does not follow" in message and "What to do" in message
        assert fake.torque() == [False] * 4
        servo = fake.servo(dxl_id)
        lag = max(abs(goal - pos) for _, goal, pos in servo.goal_log) * TICK
        assert lag <= following_error + TICK
        # the goals stopped as soon as the next one would have been too far ahead of the stalled servo
        after_stall = [goal for t, goal, _ in servo.goal_log if t > servo.stall_time]
        step = cfg.max_velocity * cfg.command_period
        assert len(after_stall) <= math.ceil(following_error / step) + 1
    assert_goals_on_the_checked_path(fake, cfg, following_error)


def test_silent_stall_in_a_recording_stops_it_naming_the_joint(tmp_path):
    with FakeDynamixelBus() as fake:
        cfg = _config(fake)
        poses = [pose_for_index(1, i, cfg.limits_array) for i in (0, 1)]
        j = int(np.argmax(np.abs(poses[1] - poses[0])))  # the joint with the longest way to frame 1
        assert abs(poses[1][j] - poses[0][j]) > 3 * cfg.following_error
        dxl_id = cfg.ids[j]
        bus = DynamixelBus(cfg)
        with pytest.raises(StoppedError) as info, _writer(tmp_path / "r", cfg) as w:
            record(bus, ConstantCamera(), w, 6, seed=1, progress=False,
                   on_frame=lambda i: fake.stall(dxl_id, after_goal_writes=2) if i == 0 else None)
        bus.close()
        assert fake.torque() == [False] * 4
        assert_goals_on_the_checked_path(fake, cfg)
    message = str(info.value)
    assert f"servo ID {dxl_id} ({cfg.joint_names[j]}) does not follow" in message and "\n" not in message
    assert "(1 frames kept, torque off)" in message and len(read_recording(tmp_path / "r")) == 1


def test_glitch_on_the_read_that_is_recorded_is_read_again(fake, arm_config, tmp_path):
    bus = DynamixelBus(arm_config)
    original_sleep = bus._sleep

    def sleep(seconds):  # the first reads after each settle delay return a glitch on the base
        original_sleep(seconds)
        if seconds == 0.037:
            fake.glitch(1, GLITCH)

    bus._sleep = sleep
    with _writer(tmp_path / "r", arm_config) as w:
        summary = record(bus, ConstantCamera(), w, 3, seed=2, settle_delay=0.037, progress=False)
    bus.close()
    rec = read_recording(tmp_path / "r")
    assert summary.recorded == 3 and summary.max_error <= arm_config.settle_tol
    np.testing.assert_allclose(rec.q, rec.goal, atol=arm_config.settle_tol)


def test_glitch_on_the_read_of_an_unsettled_frame_is_read_again(fake, arm_config, tmp_path):
    cfg = dataclasses.replace(arm_config, settle_timeout=0.1)
    fake.servo(2).droop = 40  # the shoulder stops 0.06 rad short of every goal: no frame settles
    bus = DynamixelBus(cfg)
    original = bus.wait_until_settled

    def settle(*args, **kw):
        try:
            return original(*args, **kw)
        except TimeoutError:
            fake.glitch(2, GLITCH)  # the read after the settle timeout
            raise

    bus.wait_until_settled = settle
    with _writer(tmp_path / "r", cfg) as w, pytest.warns(UserWarning, match="rest pose"):
        summary = record(bus, ConstantCamera(), w, 2, seed=2, progress=False, allow_unsettled=True)
    bus.close()
    rec = read_recording(tmp_path / "r")
    assert summary.recorded == 2 and summary.unsettled == 2
    np.testing.assert_allclose(rec.q, rec.goal, atol=40 * TICK + 2 * TICK)


def test_glitch_on_a_calibration_read_does_not_reach_the_offsets():
    with FakeDynamixelBus(positions=(2148, 2048, 1998, 3072)) as fake:
        fake.glitch(4, -GLITCH, after_reads=2)
        cfg = ArmConfig(port=fake.port, baudrate=1_000_000, retries=2)
        assert measure_offsets(cfg) == [100, 0, -50, 1024]


def test_a_glitch_at_every_read_site_keeps_every_goal_on_the_checked_path(tmp_path):
    slow = 3000.0  # ticks/s (4.6 rad/s): the servos fall behind the 8 rad/s goals, so every site of a move is reached
    with FakeDynamixelBus(speed=slow) as fake:
        cfg = _config(fake)
        _, clean = _record_one_frame(fake, cfg, tmp_path / "clean")
    sites = list(dict.fromkeys(clean))  # each distinct call chain that read Present Position, in order
    callers = {frame.split(":")[1] for site in sites for frame in site}
    assert len(sites) >= 4 and {"enable_torque", "move_to", "wait_until_settled", "record"} <= callers, sites
    for k, site in enumerate(sites):
        with FakeDynamixelBus(speed=slow) as fake:
            cfg = _config(fake)
            dxl_id, delta = cfg.ids[k % 4], (GLITCH if k % 2 else -700)
            armed = []

            def before(now, site=site, dxl_id=dxl_id, delta=delta, armed=armed, fake=fake):
                if now == site and not armed:
                    armed.append(now)
                    fake.glitch(dxl_id, delta)

            summary, _ = _record_one_frame(fake, cfg, tmp_path / f"site{k}", before)
            assert armed == [site]
            assert summary.recorded == 1, site
            assert fake.torque() == [False] * 4
            assert_goals_on_the_checked_path(fake, cfg)
        rec = read_recording(tmp_path / f"site{k}")
        np.testing.assert_allclose(rec.q, rec.goal, atol=cfg.settle_tol, err_msg=str(site))


def test_torque_off_servo_reads_are_not_checked_against_an_old_goal(fake, arm_config):
    with DynamixelBus(arm_config) as bus:
        bus.enable_torque()
        bus.move_to(np.array([0.5, 0.0, 0.0, 0.0]))
        bus.wait_until_settled()
        bus.disable_torque()
        fake.servo(1).position = 2048.0  # the limp arm was moved back by hand
        fake.servo(1)._put(132, 4, 2048)
        bus.enable_torque()  # holds where it is now, not at the old goal
        assert fake.servo(1).get(116, 4) == 2048
    assert fake.torque() == [False] * 4
    assert p.INST_SYNC_WRITE in {pk.instruction for pk in fake.packets}

import math

import numpy as np
import pytest

from hardware import protocol as p
from hardware.bus import (
    ACCELERATION_UNIT,
    ADDR_DRIVE_MODE,
    ADDR_PROFILE_ACCELERATION,
    ADDR_PROFILE_VELOCITY,
    VELOCITY_UNIT,
    DynamixelBus,
    profile_units,
)
from hardware.config import ArmConfig
from hardware.motion import interpolate, path_is_valid, plan, profile_duration
from hardware.sim_arm import SimArmBus

TICK = 2 * math.pi / 4096


def test_interpolated_goals_stay_within_velocity_and_acceleration():
    rng = np.random.default_rng(0)
    for _ in range(20):
        q0, q1 = rng.uniform(-1.5, 1.5, 4), rng.uniform(-1.5, 1.5, 4)
        v, a, dt = rng.uniform(0.5, 3), rng.uniform(2, 20), 0.02
        g = interpolate(q0, q1, v, a, dt)
        np.testing.assert_array_equal(g[-1], q1)
        path = np.vstack([q0, g, q1])
        assert np.abs(np.diff(path, axis=0)).max() <= v * dt + 1e-12
        assert np.abs(np.diff(path, n=2, axis=0)).max() <= a * dt**2 + 1e-12
        assert len(g) == math.ceil(profile_duration(float(np.abs(q1 - q0).max()), v, a) / dt - 1e-9)


def test_every_goal_on_the_wire_follows_the_profile_written_at_connect(fake, arm_config):
    with DynamixelBus(arm_config) as bus:
        v_units, a_units = profile_units(arm_config.max_velocity, arm_config.max_acceleration)
        for i in (1, 2, 3, 4):
            assert fake.servo(i).get(ADDR_PROFILE_VELOCITY, 4) == v_units
            assert fake.servo(i).get(ADDR_PROFILE_ACCELERATION, 4) == a_units
        assert v_units * VELOCITY_UNIT <= arm_config.max_velocity < (v_units + 1) * VELOCITY_UNIT
        assert a_units * ACCELERATION_UNIT <= arm_config.max_acceleration
        bus.enable_torque()
        first = len(fake.packets)
        bus.move_to(np.array([1.2, -0.8, 0.5, -1.4]))
        bus.move_to(np.array([-1.0, 0.9, -1.5, 1.5]))
        q = bus.wait_until_settled()
        np.testing.assert_allclose(q, [-1.0, 0.9, -1.5, 1.5], atol=arm_config.settle_tol)
    goals = []
    for pk in fake.packets[first:]:
        if pk.instruction == p.INST_SYNC_WRITE and pk.params[:2] == bytes((116, 0)):
            block = pk.params[4:]
            goals.append([int.from_bytes(block[k + 1 : k + 5], "little", signed=True) for k in range(0, 20, 5)])
    ticks = np.asarray(goals, dtype=np.float64)
    assert len(ticks) > 20
    dt = arm_config.command_period
    assert np.abs(np.diff(ticks, axis=0)).max() <= arm_config.max_velocity * dt / TICK + 1
    assert np.abs(np.diff(ticks, n=2, axis=0)).max() <= arm_config.max_acceleration * dt**2 / TICK + 2
    lo, hi = zip(*(arm_config.tick_range(j) for j in range(4)), strict=True)
    assert (ticks >= np.array(lo)).all() and (ticks <= np.array(hi)).all()


def test_eeprom_limits_narrower_than_the_config_are_refused_before_any_motion(fake, arm_config):
    fake.servo(2)._put(48, 4, 3000)  # max position limit: about +1.47 rad, config asks +1.5708
    with pytest.raises(ValueError, match=r"arm\.limits\[1\] .*shoulder, ID 2.*\[1024, 3072\].*EEPROM.*\[0, 3000\]"):
        DynamixelBus(arm_config)
    sent = [(pk.instruction, pk.params[:2]) for pk in fake.packets]
    assert (p.INST_SYNC_WRITE, bytes((116, 0))) not in sent
    assert not any(ins == p.INST_WRITE and prm == bytes((64, 0)) and pk.params[2] == 1
                   for (ins, prm), pk in zip(sent, fake.packets, strict=True))
    assert fake.torque() == [False] * 4


def test_time_based_profile_is_switched_to_velocity_based(fake, arm_config):
    fake.servo(1)._put(ADDR_DRIVE_MODE, 1, 0x05)  # time-based profile + reverse mode
    with DynamixelBus(arm_config):
        assert fake.servo(1).get(ADDR_DRIVE_MODE, 1) == 0x01


def test_motion_settings_are_checked():
    with pytest.raises(ValueError, match="arm.max_velocity = 0"):
        ArmConfig(max_velocity=0)
    with pytest.raises(ValueError, match="arm.max_acceleration"):
        ArmConfig(max_acceleration=1e4)


def test_path_goes_through_rest_when_the_straight_line_collides():
    def is_valid(q):  # a forbidden box between the two poses, away from the rest pose
        return not (abs(q[0]) < 0.2 and q[1] > 0.5)

    q0, q1, rest = np.array([-1.0, 1.0, 0, 0]), np.array([1.0, 1.0, 0, 0]), np.zeros(4)
    assert not path_is_valid(q0, q1, is_valid)
    route = plan(q0, q1, is_valid, via=rest)
    assert len(route) == 2 and np.array_equal(route[0], rest)
    with pytest.raises(ValueError, match="no collision-free path"):
        plan(q0, q1, lambda q: not (abs(q[0]) < 0.2), via=rest)


def test_sim_moves_avoid_self_collision_along_the_path():
    bus = SimArmBus(ArmConfig(), resolution=16)
    sent = []
    original = bus._send_goals
    bus._send_goals = lambda q: (sent.append(q.copy()), original(q))
    bus.enable_torque()
    rng = np.random.default_rng(3)
    for _ in range(4):
        q = rng.uniform(-1.5, 1.5, 4)
        while not bus.is_valid(q):
            q = rng.uniform(-1.5, 1.5, 4)
        bus.move_to(q, bus.is_valid, via=np.zeros(4))
    assert len(sent) > 10 and all(bus.is_valid(g) for g in sent)

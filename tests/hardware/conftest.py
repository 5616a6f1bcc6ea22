import math

import numpy as np
import pytest

from hardware import protocol as p
from hardware.config import ArmConfig
from hardware.fake_bus import FakeDynamixelBus

TICK = 2 * math.pi / 4096


@pytest.fixture
def fake():
    with FakeDynamixelBus() as bus:
        yield bus


@pytest.fixture
def arm_config(fake):
    return ArmConfig(port=fake.port, baudrate=1_000_000, retries=2, settle_timeout=1.0, max_velocity=8.0,
                     max_acceleration=80.0)


class ConstantCamera:
    """A camera double: a fixed grey frame, counting reads."""

    def __init__(self, resolution: int = 16) -> None:
        self.resolution, self.reads = resolution, 0

    def read(self) -> np.ndarray:
        self.reads += 1
        return np.full((self.resolution, self.resolution, 3), 128, np.uint8)

    def info(self) -> dict:
        return {"type": "constant"}


@pytest.fixture(scope="session")
def sim_recording(tmp_path_factory):
    """A 20-frame, 32x32 recording of the simulated arm (made once per test session)."""
    from hardware.camera import SimCamera
    from hardware.record import record
    from hardware.recording import RecordingWriter
    from hardware.sim_arm import SimArmBus

    path = tmp_path_factory.mktemp("rec") / "sim"
    bus = SimArmBus(ArmConfig(), resolution=32)
    manifest = {"joint_names": list(bus.config.joint_names), "resolution": 32, "seed": 5, "source": "sim",
                "white_wall": True, "arm": bus.config.to_dict()}
    with RecordingWriter(path, manifest) as writer:
        record(bus, SimCamera(bus), writer, 20, seed=5, is_valid=bus.is_valid, progress=False)
    return path


def wire_goals(fake: FakeDynamixelBus, ids: tuple[int, ...], first: int = 0) -> np.ndarray:
    """(K, n) ticks of every Goal Position sync write on the wire, in ``ids`` order."""
    rows = []
    for pk in fake.packets[first:]:
        if pk.instruction == p.INST_SYNC_WRITE and pk.params[:2] == bytes((116, 0)):
            block = pk.params[4:]
            got = {block[k]: int.from_bytes(block[k + 1 : k + 5], "little", signed=True)
                   for k in range(0, len(block), 5)}
            rows.append([got[i] for i in ids])
    return np.asarray(rows, dtype=np.float64).reshape(-1, len(ids))


def torque_writes(fake: FakeDynamixelBus, value: int, first: int = 0) -> list[int]:
    """IDs, in order, of every single write of ``value`` to Torque Enable (address 64) on the wire."""
    return [pk.id for pk in fake.packets[first:]
            if pk.instruction == p.INST_WRITE and pk.params[:2] == bytes((64, 0)) and pk.params[2:] == bytes((value,))]


def assert_goals_on_the_checked_path(fake: FakeDynamixelBus, cfg: ArmConfig, following_error: float = 0.3) -> None:
    """Every goal on the wire inside its joint's limits and within its speed limit of the goal before; every goal
    a servo accepted within ``following_error`` (+1 tick) of where the servo was, the first one where it was."""
    ticks = wire_goals(fake, cfg.ids)
    for j, dxl_id in enumerate(cfg.ids):
        lo, hi = cfg.tick_range(j)
        assert ticks[:, j].min(initial=lo) >= lo and ticks[:, j].max(initial=hi) <= hi, (dxl_id, ticks[:, j])
        log = fake.servo(dxl_id).goal_log
        if log:
            assert abs(log[0][1] - log[0][2]) <= 1, (dxl_id, log[0])  # held where it was
            lag = max(abs(goal - pos) for _, goal, pos in log)
            assert lag <= following_error / TICK + 1, (dxl_id, lag * TICK)
    steps = np.abs(np.diff(ticks, axis=0)).max(axis=0, initial=0.0)
    assert np.all(steps <= cfg.velocity_limits * cfg.command_period / TICK + 1), steps

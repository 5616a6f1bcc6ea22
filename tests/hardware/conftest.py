import numpy as np
import pytest

from hardware.config import ArmConfig
from hardware.fake_bus import FakeDynamixelBus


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

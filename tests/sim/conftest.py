import numpy as np
import pytest

import sim  # noqa: F401  (sets MUJOCO_GL before anything imports mujoco)
from sim import ArmSimulator


@pytest.fixture(scope="session")
def arm() -> ArmSimulator:
    with ArmSimulator() as s:
        yield s


@pytest.fixture(scope="session")
def valid_poses(arm: ArmSimulator) -> np.ndarray:
    return arm.sample_valid_poses(12, rng=1234)

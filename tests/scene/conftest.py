import numpy as np
import pytest

import sim  # noqa: F401  (sets MUJOCO_GL before anything imports mujoco)
from sim import ArmSimulator
from sim.robot import robot_xml
from sim.scene import SceneRenderer


@pytest.fixture(scope="module")
def arm32() -> ArmSimulator:
    with ArmSimulator(resolution=32) as s:
        yield s


@pytest.fixture(scope="module")
def textures() -> list[np.ndarray]:
    rng = np.random.default_rng(0)
    return [rng.integers(0, 256, (40, 50, 3), dtype=np.uint8) for _ in range(3)]


@pytest.fixture(scope="module")
def renderer(arm32, textures) -> SceneRenderer:
    r = SceneRenderer(robot_xml(), arm32.camera, 80, 64, textures, texture_size=16, shadow_size=256,
                      mask_size=64)
    yield r
    r.close()

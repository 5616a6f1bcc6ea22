"""Other robots for the robustness tests: a 2-joint and a 3-joint URDF arm (the 2-joint one is tests.sim's), and
a SelfSimRobot npz of a 2-joint arm."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from selfmodel.data.npz import NpzData, write_npz
from tests.sim.robots import INERTIAL, two_dof_urdf


def two_joint_urdf(folder: Path) -> Path:
    """A yaw and a pitch through the origin, two box links (:func:`tests.sim.robots.two_dof_urdf`)."""
    return two_dof_urdf(Path(folder) / "two.urdf")


def three_joint_urdf(folder: Path) -> Path:
    """The 2-joint arm with an elbow (a second pitch) and a third link."""
    text = two_dof_urdf(Path(folder) / "base_of_three.urdf").read_text()
    elbow = f"""  <link name="forearm">{INERTIAL}<visual><origin xyz="0 0 0.05"/><geometry><box size="0.025 0.03 0.1"/>
    </geometry></visual><collision><origin xyz="0 0 0.05"/><geometry><box size="0.025 0.03 0.1"/></geometry>
    </collision></link>
  <joint name="elbow" type="revolute"><parent link="arm"/><child link="forearm"/><origin xyz="0 0 0.16"/>
    <axis xyz="0 1 0"/><limit lower="-1.5707963" upper="1.5707963" effort="1" velocity="1"/></joint>
</robot>"""
    path = Path(folder) / "three.urdf"
    path.write_text(text.replace("</robot>", elbow).replace('name="two"', 'name="three"'))
    return path


def write_two_joint_npz(path: Path, n: int = 24, size: int = 16) -> Path:
    """A SelfSimRobot file of a 2-joint arm: random boxes as its silhouettes, angles in degrees."""
    g = np.random.default_rng(1)
    images = np.zeros((n, size, size), np.float32)
    for k in range(n):
        r, c = g.integers(2, size - 6, 2)
        images[k, r : r + 4, c : c + 3] = 1.0
    return write_npz(path, NpzData(images, g.uniform(-80, 80, (n, 2)), 0.5 * size / np.tan(np.radians(21.0))))

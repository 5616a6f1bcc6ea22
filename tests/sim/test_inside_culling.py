"""The inside test culls points by each geom's bounding sphere: the same answer as testing every point."""

import numpy as np
import pytest

import sim  # noqa: F401
from selfmodel.metrics.shape import voxel_grid
from sim import ArmSimulator
from sim.robot import RobotOptions
from tests.sim.robots import package_urdf, six_dof_mjcf


def _every_point(arm: ArmSimulator, q, pts: np.ndarray) -> np.ndarray:
    """The test without culling: a zero bounding radius means 'test every point'."""
    saved = arm.model.geom_rbound.copy()
    arm.model.geom_rbound[:] = 0.0
    try:
        return arm.inside(q, pts)
    finally:
        arm.model.geom_rbound[:] = saved


@pytest.mark.parametrize("robot", ["arm", "mesh_urdf", "six_dof"])
def test_culled_inside_test_equals_testing_every_point(robot, tmp_path):
    if robot == "arm":
        arm = ArmSimulator()
    elif robot == "mesh_urdf":  # STL meshes (convex hulls), continuous joints
        arm = ArmSimulator(robot=RobotOptions(path=str(package_urdf(tmp_path / "ws")),
                                              joint_limits=[[-1.6, 1.6], [-1.6, 1.6], None]))
    else:
        arm = ArmSimulator(robot=RobotOptions(path=str(six_dof_mjcf(tmp_path / "six.xml"))))
    centre, radius = arm.workspace
    grid = voxel_grid(float(radius), 24).numpy().astype(np.float64) + np.asarray(centre)
    rng = np.random.default_rng(0)
    for q in arm.sample_valid_poses(3, rng=1):
        pts = np.concatenate([grid, arm.surface_points(q, 300, rng=rng) * rng.uniform(0.98, 1.02, (300, 1))])
        culled = arm.inside(q, pts)
        assert culled.sum() > 20  # the links are in the grid
        np.testing.assert_array_equal(culled, _every_point(arm, q, pts))

import math
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from selfmodel.ffksm.evaluate import predicted_occupancy
from selfmodel.ffksm.field import rotate_into_virtual_frame
from selfmodel.metrics.shape import voxel_grid
from selfmodel.tasks.chain_ik import ChainEndEffector, follow_chain
from selfmodel.tasks.trajectory import (
    SoftEndEffector,
    ee_query_points,
    follow_trajectory,
    ik_floor,
    rotate_out_of_virtual_frame,
    soft_end_effector,
    spiral,
)
from sim.arm import ArmSimulator
from tests.tasks.oracle import BallField, OracleArmField, fk


@pytest.fixture(scope="module")
def arm():
    with ArmSimulator() as s:
        yield s


def test_spiral_is_a_helix_of_the_asked_size():
    pts = spiral(centre=(0.05, 0.0, 0.17), radius=0.04, pitch=0.02, turns=2.0, n_waypoints=33, axis="x")
    assert pts.shape == (33, 3)
    off_axis = (pts[:, 1:] - torch.tensor([0.0, 0.17])).norm(dim=1)
    torch.testing.assert_close(off_axis, torch.full((33,), 0.04), atol=1e-6, rtol=0)
    assert float(pts[-1, 0] - pts[0, 0]) == pytest.approx(0.04, abs=1e-6)  # two turns of 0.02
    with pytest.raises(ValueError, match="axis must be one of"):
        spiral(axis="w")


def test_the_oracle_forward_kinematics_is_the_simulator_s(arm):
    q = torch.from_numpy(arm.sample_valid_poses(20, rng=4)).double()
    true = np.stack([arm.end_effector(x) for x in q.numpy()])
    np.testing.assert_allclose(fk(q).numpy(), true, atol=1e-6)


def test_virtual_frame_rotations_are_inverse():
    g = torch.Generator().manual_seed(0)
    p = torch.rand(50, 3, generator=g) - 0.5
    q = torch.rand(3, 4, generator=g) * math.pi - math.pi / 2
    back = rotate_into_virtual_frame(rotate_out_of_virtual_frame(p, q), q)
    torch.testing.assert_close(back, p[None].expand(3, -1, -1), atol=1e-6, rtol=0)


def test_soft_estimate_agrees_with_the_occupied_voxel_definition_on_a_known_ball():
    field = BallField(radius=0.03)
    q = torch.tensor([[0.3, -0.4, 0.5, 0.0]])
    centre = field.centre_at(q)[0]
    exact = centre + 0.03 * centre / centre.norm()  # the ball's point farthest from the origin
    grid = voxel_grid(0.27, 96)
    module = SimpleNamespace(field=field, renderer=SimpleNamespace(activation="relu"))
    occ = predicted_occupancy(module, q[0], grid, 0.5)
    pts = grid[occ]
    hard = pts[pts.norm(dim=1).argmax()]
    soft = soft_end_effector(field, q, ee_query_points(0.27, spacing=0.004, slab=None), beta=600.0)[0]
    # The voxel definition, up to its 5.6 mm grid (the ball's far cap is flat: the farthest voxel may sit
    # beside the farthest point); the soft one, up to its averaging over the cap.
    assert float((hard - exact).norm()) < 0.012
    assert float((soft - exact).norm()) < 0.006
    assert float((soft - hard).norm()) < 0.012


def test_soft_estimate_has_the_gradient_of_the_moving_body():
    field = BallField(radius=0.03, scale=0.04)
    pts = ee_query_points(0.27, spacing=0.006, slab=None)
    q = torch.tensor([[0.2, -0.3, 0.4, 0.0]])

    def exact(x):  # the ball's farthest point from the origin, analytically
        c = field.centre_at(x)[0]
        return c + 0.03 * c / c.norm()

    jac = torch.autograd.functional.jacobian(lambda x: soft_end_effector(field, x, pts, beta=300.0)[0], q)[:, 0]
    expected = torch.autograd.functional.jacobian(exact, q)[:, 0]
    assert float(expected[:, :3].abs().max()) > 0.03  # joints 0-2 move the ball by centimetres per radian
    # Up to the query grid and the averaging over the cap, within a quarter of the largest entry.
    torch.testing.assert_close(jac, expected, atol=0.011, rtol=0)


def test_soft_estimate_on_a_perfect_arm_field_sits_at_the_tip(arm):
    q = torch.from_numpy(arm.sample_valid_poses(24, rng=7)).float().requires_grad_(True)
    est = SoftEndEffector(OracleArmField(200.0), 0.265, spacing=0.01)(q)
    err = (est - fk(q.detach().double()).float()).norm(dim=1)
    # The farthest occupied points are the tip face (or its far edge when the last link is oblique).
    assert float(err.mean()) < 0.02
    est.sum().backward()
    assert torch.isfinite(q.grad).all()
    assert (q.grad.abs() > 0).float().mean(0).min() > 0.9  # every joint moves the estimate


def test_following_with_a_perfect_model_tracks_to_a_millimetre(arm):
    targets = spiral(n_waypoints=10, turns=1.0)
    res = follow_trajectory(lambda q: fk(q.double()).float(), arm, targets, steps=60, first_steps=100,
                            restarts=4, rest_weight=1e-6, generator=torch.Generator().manual_seed(1))
    assert res["error_mean"] < 1e-3
    assert res["q"].abs().max() <= math.pi / 2 + 1e-6
    floor = ik_floor(arm, targets, restarts=4)
    assert floor["error_max"] < 5e-4


def test_following_refuses_unreachable_targets_and_bad_settings(arm):
    with pytest.raises(ValueError, match="the arm reaches at most"):
        follow_trajectory(fk, arm, torch.tensor([[0.0, 0.0, 0.4]]))
    with pytest.raises(ValueError, match="steps must be an int >= 1"):
        follow_trajectory(fk, arm, spiral(n_waypoints=3), steps=0)


def _perfect_chain(arm, resolution: int) -> ChainEndEffector:
    """The chain of a perfect field of the arm (the oracle's links as a density)."""
    field = OracleArmField(2000.0)

    def occupied(points, q):
        sigma, _ = field(points[None].expand(len(q), -1, -1), q)
        return sigma > 0

    limits = torch.tensor(np.array(arm.joint_limits), dtype=torch.float32)
    return ChainEndEffector(occupied, float(arm.workspace[1]), limits, resolution=resolution)


def test_following_with_the_chain_of_a_perfect_field_tracks_within_a_centimetre(arm):
    ee = _perfect_chain(arm, 40)
    res = follow_chain(ee, arm, spiral(n_waypoints=5, turns=0.5), relinearize=3, restarts=2)
    assert res["error_mean"] < 0.01
    assert float(res["model_error"].mean()) < 0.01  # it also knows where it put the tip
    with pytest.raises(ValueError, match="relinearize must be an int >= 1"):
        follow_chain(ee, arm, spiral(n_waypoints=2), relinearize=0)


def test_a_warm_start_the_chain_cannot_leave_is_retried_from_random_poses(arm):
    ee = _perfect_chain(arm, 32)
    lo, hi = ee.limits[:, 0], ee.limits[:, 1]
    poses = torch.rand(6, 4, generator=torch.Generator().manual_seed(3)) * (hi - lo) + lo
    targets = torch.from_numpy(np.stack([arm.end_effector(q.double().numpy()) for q in poses])).float()  # reachable
    warm = follow_chain(ee, arm, targets, relinearize=3, restarts=2, retry_tolerance=None)
    retried = follow_chain(ee, arm, targets, relinearize=3, restarts=2, retry_tolerance=0.005)
    assert warm["error_max"] > 0.03  # far-apart waypoints: a warm start ends in a fold
    assert retried["error_max"] < 0.01
    assert float(retried["model_error"].max()) < 0.01
    with pytest.raises(ValueError, match="retry_tolerance must be a positive distance"):
        follow_chain(ee, arm, targets[:1], retry_tolerance=0.0)
    with pytest.raises(ValueError, match="retry_tolerance must be a positive distance"):
        follow_chain(ee, arm, targets[:1], retry_tolerance="near")

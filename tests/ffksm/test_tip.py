"""The tip of the chain (selfmodel.ffksm.tip): joint axes and the end-effector read from a field alone, checked on
fields with known answers (the arm's exact links, tests/tasks/oracle.py)."""

import math

import numpy as np
import pytest
import torch

from selfmodel.ffksm.tip import chain_axes, chain_tip, fit_joint_axis, joint_values, rotate_about, turn_chain
from selfmodel.metrics.shape import voxel_grid
from sim.arm import ArmSimulator
from tests.tasks.oracle import OracleArmField, fk


@pytest.fixture(scope="module")
def arm():
    with ArmSimulator() as s:
        yield s


def oracle_body(extra_joints: int = 0):
    """The arm's exact links as an occupancy function; ``extra_joints`` more entries of q that move nothing
    (a roll of a symmetric flange at the chain's end)."""
    field = OracleArmField(2000.0)

    def occupied(points: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
        sigma, _ = field(points[None].expand(len(q), -1, -1), q[:, :4])
        return sigma > 0

    return occupied


def grid_of(arm, resolution: int = 48):
    radius = float(arm.workspace[1])
    g = voxel_grid(radius, resolution)
    return g[g.norm(dim=1) <= radius], 2 * radius / resolution


def test_a_revolute_axis_is_recovered_from_turned_centroids():
    g = torch.Generator().manual_seed(0)
    axis = torch.nn.functional.normalize(torch.randn(3, generator=g), dim=0)
    pivot = torch.tensor([0.05, -0.02, 0.12])
    start = pivot + torch.tensor([0.06, 0.03, -0.01])
    turns = torch.tensor([0.0, -1.0, -0.5, 0.5, 1.0])
    pts = torch.stack([rotate_about(start, pivot, axis, t) for t in turns])
    fit = fit_joint_axis(pts + 1e-4 * torch.randn(pts.shape, generator=g), turns)
    assert torch.allclose(fit.direction, axis, atol=1e-2)  # the sign follows the turns
    off = fit.pivot - pivot  # anywhere on the axis
    assert float((off - (off @ axis) * axis).norm()) < 2e-3
    assert fit.angle_error < 0.05
    assert fit_joint_axis(pts, -turns * 2) is None  # turns that are not the asked ones: no such joint
    line = start + torch.linspace(0, 0.1, 5)[:, None] * axis  # a translation
    assert fit_joint_axis(line, turns) is None
    assert fit_joint_axis(pts[:2], turns[:2]) is None


def test_other_values_of_a_joint_stay_inside_its_limits():
    lim = torch.tensor([[-1.0, 1.0]])
    assert joint_values(torch.tensor([0.9]), 0, (-0.5, 0.5, 1.0), lim).tolist() == pytest.approx([0.4, 1.0])
    assert len(joint_values(torch.tensor([1.0]), 0, (0.5, 1.0), lim)) == 0


def test_the_tip_of_the_chain_is_the_arm_s_tip_on_its_exact_body(arm):
    points, spacing = grid_of(arm)
    lim = torch.tensor(np.array(arm.joint_limits), dtype=torch.float32)
    q = torch.from_numpy(arm.sample_valid_poses(30, rng=3)).float()
    occupied = oracle_body()
    chain, farthest = [], []
    for qk in q:
        true = fk(qk[None].double())[0].float()
        chain.append(float((chain_tip(occupied, qk, points, spacing, lim).tip - true).norm()))
        body = points[occupied(points, qk[None])[0]]
        farthest.append(float((body[body.norm(dim=1).argmax()] - true).norm()))
    # Within a third of a 1.1 cm cell on average; the farthest occupied point is centimetres off where the last
    # link points sideways or back.
    assert np.mean(chain) < 0.005 and np.max(chain) < 0.025
    assert np.mean(farthest) > 3 * np.mean(chain)


def test_a_last_joint_that_moves_nothing_hands_the_tip_to_the_joint_before(arm):
    points, spacing = grid_of(arm, 32)
    lim = torch.tensor(np.array([*arm.joint_limits, [-math.pi, math.pi]]), dtype=torch.float32)
    q = torch.from_numpy(arm.sample_valid_poses(4, rng=5)).float()
    for qk in q:
        est = chain_tip(oracle_body(1), torch.cat([qk, torch.zeros(1)]), points, spacing, lim)
        assert est.joint in (2, 3)  # never the joint that moves nothing
        assert float((est.tip - fk(qk[None].double())[0].float()).norm()) < 0.025


def test_the_chain_s_axes_move_the_tip_as_the_arm_does(arm):
    """The axes found at one pose are a kinematic model of the arm: turning them by a change of the joints puts
    the tip where the arm's own kinematics do, also for changes far from small."""
    points, spacing = grid_of(arm)
    lim = torch.tensor(np.array(arm.joint_limits), dtype=torch.float32)
    occupied = oracle_body()
    q0 = torch.tensor([0.3, -0.4, 0.5, -0.6])
    found = chain_axes(occupied, q0, points, spacing, lim)
    assert all(axis is not None for axis, _ in found)
    tip = chain_tip(occupied, q0, points, spacing, lim, axes=found).tip
    axes = [axis for axis, _ in found]
    for delta in (torch.tensor([0.2, 0.0, 0.0, 0.0]), torch.tensor([0.0, 0.0, -0.3, 0.4]),
                  torch.tensor([-0.3, 0.3, 0.3, -0.3])):
        moved = turn_chain(tip, axes, delta)
        true = fk((q0 + delta)[None].double())[0].float()
        assert float((moved - true).norm()) < 0.015


def test_a_speck_that_flickers_with_the_last_joint_at_the_base_does_not_pull_the_tip_there(arm):
    """A learned field's still parts come and go a little with a distal joint: here a speck beside the base is
    in the body only for some values of the last joint. What that joint carries is then two pieces, and the tip
    comes from the link's piece, not from the speck far from it."""
    points, spacing = grid_of(arm)
    lim = torch.tensor(np.array(arm.joint_limits), dtype=torch.float32)
    exact = oracle_body()

    def flickering(pts: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
        speck = (pts - torch.tensor([0.05, 0.05, -0.02])).abs().amax(dim=1) <= 0.6 * spacing  # one cell
        on = (torch.sin(5.0 * q[:, 3]) > 0)[:, None]  # the speck appears at some values of joint 3 only
        return exact(pts, q) | (on & speck[None])

    q = torch.from_numpy(arm.sample_valid_poses(12, rng=7)).float()
    errors = [float((chain_tip(flickering, qk, points, spacing, lim).tip - fk(qk[None].double())[0].float()).norm())
              for qk in q]
    assert np.mean(errors) < 0.01 and np.max(errors) < 0.03


def test_a_grid_too_coarse_for_the_last_link_zooms_in_on_what_the_joint_before_carries(arm):
    # 24 cells across the workspace (2.2 cm): the last link is too few cells to show its joint's turn, as a
    # long arm's wrist is on the default grid
    points, spacing = grid_of(arm, 24)
    lim = torch.tensor(np.array(arm.joint_limits), dtype=torch.float32)
    q = torch.from_numpy(arm.sample_valid_poses(10, rng=3)).float()
    occupied = oracle_body()
    errors = {}
    for zoom in (1, 4):
        ests = [chain_tip(occupied, qk, points, spacing, lim, zoom=zoom) for qk in q]
        true = fk(q.double()).float()
        errors[zoom] = np.mean([float((e.tip - t).norm()) for e, t in zip(ests, true, strict=True)])
        if zoom == 4:
            assert all(e.joint == 3 for e in ests)
    assert errors[1] > 0.008  # placed from the joint before: the cap of the last two links
    assert errors[4] < 0.004

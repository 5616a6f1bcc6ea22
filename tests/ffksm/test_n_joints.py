"""The self-model with 1 to 7 joints: input size, virtual frames about any axes, the kinematic and data checks
of the joint convention, static parts, and training end to end on 2-DOF, 6-DOF, URDF and npz robots."""

import json
import math

import numpy as np
import pytest
import torch

import sim  # noqa: F401
from selfmodel.encoding import encoded_dim
from selfmodel.ffksm.convention import candidate_conventions, check_convention, depth_mirror
from selfmodel.ffksm.field import FFKSMField, rotate_into_virtual_frame, rotate_out_of_virtual_frame
from selfmodel.ffksm.static import StaticParts, composite_static, constant_pixels
from selfmodel.run.train import train
from sim import ArmSimulator
from sim.robot import RobotOptions, check_virtual_frame
from tests.helpers import TINY, compose_config
from tests.sim.robots import package_urdf, pitch_first_mjcf, six_dof_mjcf, two_dof_mjcf


@pytest.mark.parametrize(("n", "prior", "inputs"), [(2, False, 2), (6, False, 6), (6, True, 4), (7, "auto", 7),
                                                     (2, True, 1)])
def test_kinematic_input_size_follows_the_joint_count(n, prior, inputs):
    field = FFKSMField(width=16, num_frequencies=2, joint_frequencies=3, n_joints=n, virtual_frame_prior=prior)
    assert field.kin_encoder[0].in_features == encoded_dim(inputs, 3)
    sigma, vis = field(torch.randn(2, 5, 3) * 0.1, torch.rand(2, n))
    assert sigma.shape == vis.shape == (2, 5)


def test_general_virtual_frame_matches_ffksms_and_inverts():
    g = torch.Generator().manual_seed(0)
    p = torch.randn(3, 7, 3, generator=g)
    q = (torch.rand(3, 5, generator=g) - 0.5) * 3
    axes = torch.tensor([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
    torch.testing.assert_close(rotate_into_virtual_frame(p, q, axes, (0, 1)), rotate_into_virtual_frame(p, q))
    other = torch.tensor([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
    back = rotate_out_of_virtual_frame(rotate_into_virtual_frame(p, q, other, (2, 4)), q, other, (2, 4))
    torch.testing.assert_close(back, p, atol=1e-5, rtol=0)


def test_auto_field_decided_ignores_the_frame_joints_in_its_encoder():
    field = FFKSMField(width=16, num_frequencies=2, n_joints=4, virtual_frame_prior="auto")
    assert not field.virtual_frame_prior and "free-form on all 4 joints" in field.describe_virtual_frame()
    field.set_virtual_frame([[0, 0, -1], [0, -1, 0]], (0, 1))
    assert field.virtual_frame_prior
    q = torch.tensor([[0.3, -0.2, 0.5, 0.1]])
    q2 = q.clone()
    q2[0, :2] = torch.tensor([1.0, 0.7])
    torch.testing.assert_close(field.kinematic_input(q), field.kinematic_input(q2))
    # The choice travels with the weights.
    again = FFKSMField(width=16, num_frequencies=2, n_joints=4, virtual_frame_prior="auto")
    again.load_state_dict(field.state_dict())
    assert again.virtual_frame_prior and again.vf_axes.tolist() == [[0, 0, -1], [0, -1, 0]]
    with pytest.raises(ValueError, match="fixed"):
        FFKSMField(n_joints=4, virtual_frame_prior=True).set_virtual_frame(None)


def test_kinematic_check_accepts_the_default_arm_and_rejects_a_pitch_first_arm(tmp_path):
    arm = ArmSimulator()
    found = check_virtual_frame(arm.model, arm.joints)
    assert found.ok and np.allclose(found.axes, [[0, 0, 1], [0, 1, 0]])
    pitch = ArmSimulator(robot=RobotOptions(path=str(pitch_first_mjcf(tmp_path / "p.xml"))))
    found = check_virtual_frame(pitch.model, pitch.joints)
    assert not found.ok and "is not a yaw" in found.reason
    two = ArmSimulator(robot=RobotOptions(path=str(two_dof_mjcf(tmp_path / "two.xml"))))
    assert not check_virtual_frame(two.model, two.joints).ok  # nothing left for the encoder: 3+ joints needed


@pytest.fixture(scope="module")
def arm_frames():
    arm = ArmSimulator(resolution=64, robot=RobotOptions(mask_base=True))
    q = arm.sample_valid_poses(160, rng=5)
    masks = torch.from_numpy(np.stack([arm.render(qk).robot_mask for qk in q]))[:, None].float()
    return arm, torch.from_numpy(q), masks


@pytest.mark.parametrize(("transform", "expected"), [
    (lambda q: q, ((0, 1), ((0, 0, 1), (0, 1, 0)))),
    (lambda q: q * torch.tensor([1.0, -1.0, 1.0, 1.0]), ((0, 1), ((0, 0, 1), (0, -1, 0)))),
    (lambda q: q[:, [1, 0, 2, 3]], ((1, 0), ((0, 0, 1), (0, 1, 0)))),
])
def test_data_check_finds_the_joint_convention(arm_frames, transform, expected):
    arm, q, masks = arm_frames
    cam = arm.camera
    static = constant_pixels(masks, 0.95)
    assert static.sum() > 20  # the base is in the mask
    found = check_convention(masks, transform(q), cam, float(arm.workspace[1]) + 0.05, static)
    assert found.decided, found.summary()
    assert (found.best.joints, found.best.axes) == expected, found.summary()
    assert "fits the data" in found.summary()


def test_data_check_says_none_fits_when_the_angles_are_shuffled(arm_frames):
    arm, q, masks = arm_frames
    shuffled = q[torch.randperm(len(q), generator=torch.Generator().manual_seed(0))]
    found = check_convention(masks, shuffled, arm.camera, float(arm.workspace[1]) + 0.05,
                             constant_pixels(masks, 0.95))
    assert not found.decided and "free-form" in found.summary()


def test_depth_mirror_of_ffksms_convention():
    c = candidate_conventions(4)[0]
    assert depth_mirror(c, (-1.0, 0.0, 0.0)).axes == ((0.0, 0.0, -1.0), (0.0, -1.0, 0.0))


def test_static_pixels_known_answer():
    masks = torch.zeros(20, 1, 6, 6)
    masks[:, :, 5, :] = 1
    masks[:19, :, 0, 0] = 1  # on in 95 %
    masks[:10, :, 2, 2] = 1  # on in half
    px = constant_pixels(masks, 0.95).reshape(6, 6)
    assert px[5].all() and px[0, 0] and not px[2, 2] and px.sum() == 7
    pred = torch.full((2, 3), 0.25)
    torch.testing.assert_close(composite_static(pred, torch.tensor([[True, False, False]] * 2)),
                               torch.tensor([[1.0, 0.25, 0.25]] * 2))
    parts = StaticParts()
    parts.set(px)
    empty = StaticParts()
    empty.load_state_dict(parts.state_dict())
    assert torch.equal(empty.pixels, parts.pixels)


def _train(tmp_path, overrides):
    cfg = compose_config(tmp_path / "run", tmp_path / "cache", [*TINY, *overrides])
    metrics = train(cfg)
    assert json.loads((tmp_path / "run" / "metrics.json").read_text())["test/mask_mse"] == metrics["test/mask_mse"]
    return metrics


@pytest.mark.parametrize("robot", ["two", "six"])
def test_two_and_six_joint_arms_train_and_score(tmp_path, robot, capsys):
    path = (two_dof_mjcf if robot == "two" else six_dof_mjcf)(tmp_path / f"{robot}.xml")
    metrics = _train(tmp_path, [f"data.robot={path}"])
    assert math.isfinite(metrics["test/mask_mse"]) and metrics["test/n_poses"] == 8
    assert math.isfinite(metrics["test/chamfer_l2"]) and metrics["test/nn_mask_mse"] > 0
    out = capsys.readouterr().out
    assert ("free-form on all 2 joints" in out) if robot == "two" else ("virtual frame fits" in out)


def test_urdf_with_package_meshes_and_continuous_joints_trains_end_to_end(tmp_path, capsys):
    urdf = package_urdf(tmp_path / "ws")
    tasks = ["tasks.run=[trajectory]", "+tasks.trajectory.spiral.n_waypoints=3",
             "+tasks.trajectory.spiral.centre=[0.04,0,0.1]", "+tasks.trajectory.spiral.radius=0.03",
             "+tasks.trajectory.steps=2", "+tasks.trajectory.first_steps=2"]
    metrics = _train(tmp_path, [f"data.robot={urdf}", "data.joint_limits=[[-1.6,1.6],[-1.6,1.6],null]", *tasks])
    assert math.isfinite(metrics["test/mask_mse"]) and math.isfinite(metrics["test/voxel_iou"])
    assert "static parts:" in capsys.readouterr().out  # its pedestal is in the mask
    task = {k: v for k, v in metrics.items() if k.startswith("task")}
    assert math.isfinite(task.get("task/trajectory_error_m", float("nan"))), task


def test_the_projects_arm_has_no_static_parts(tmp_path, capsys):
    """Its white base is not in the mask; the shoulder, robot in nearly every frame, stays the field's to learn
    (predicting it directly took it out of the 3-D body)."""
    metrics = _train(tmp_path, [])
    assert math.isfinite(metrics["test/mask_mse"])
    assert "static parts:" not in capsys.readouterr().out

"""Robots from URDF/MJCF files: the same arm from both formats, package:// meshes, joints, limits, base, variants."""

import numpy as np
import pytest

import sim  # noqa: F401
from sim import ArmSimulator
from sim.robot import RobotOptions, closest_point_of_axes, options_from_config, robot_spec
from tests.sim.robots import package_urdf, pitch_first_mjcf, six_dof_mjcf, two_dof_mjcf, two_dof_urdf

PKG_LIMITS = [[-1.6, 1.6], [-1.6, 1.6], None]


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("robots")
    return {"urdf": two_dof_urdf(d / "two.urdf"), "mjcf": two_dof_mjcf(d / "two.xml"),
            "six": six_dof_mjcf(d / "six.xml"), "pkg": package_urdf(d / "ws"),
            "pitch": pitch_first_mjcf(d / "pitch.xml"), "dir": d}


def test_urdf_and_mjcf_of_the_same_arm_render_identical_masks(files):
    a = ArmSimulator(robot=RobotOptions(path=str(files["urdf"]), mask_base=True))
    b = ArmSimulator(robot=RobotOptions(path=str(files["mjcf"]), mask_base=True))
    assert a.joint_names == b.joint_names == ("yaw", "pitch")
    np.testing.assert_allclose(a.joint_limits, [[-1.5707963, 1.5707963]] * 2)
    for q in a.sample_valid_poses(6, rng=3):
        ra, rb = a.render(q), b.render(q)
        assert ra.robot_mask.sum() > 50
        np.testing.assert_array_equal(ra.robot_mask, rb.robot_mask)
        np.testing.assert_allclose(a.end_effector(q), b.end_effector(q), atol=1e-6)
    # The tip of the 0.16 m link, straight up at rest; at pitch +90 deg it points along +x.
    np.testing.assert_allclose(a.end_effector([0.0, 0.0]), [0, 0, 0.16], atol=1e-6)
    np.testing.assert_allclose(a.end_effector([0.0, np.pi / 2]), [0.16, 0, 0], atol=1e-6)


def test_base_is_reported_and_in_the_mask_only_when_asked(files):
    without = ArmSimulator(robot=RobotOptions(path=str(files["urdf"]), mask_base=False)).render([0.3, 0.2])
    with_base = ArmSimulator(robot=RobotOptions(path=str(files["urdf"]), mask_base=True)).render([0.3, 0.2])
    assert with_base.base_mask.sum() > 50
    np.testing.assert_array_equal(with_base.base_mask, without.base_mask)
    assert not (without.robot_mask & without.base_mask).any()
    assert (with_base.robot_mask >= with_base.base_mask).all()
    # The white base is bright, the black base dark in the RGB frame.
    assert without.rgb[without.base_mask].min() > 200 and with_base.rgb[with_base.base_mask].max() < 90


def test_package_meshes_continuous_joints_and_limits(files):
    with pytest.raises(ValueError, match="no limits.*data.joint_limits"):
        ArmSimulator(robot=RobotOptions(path=str(files["pkg"])))
    arm = ArmSimulator(robot=RobotOptions(path=str(files["pkg"]), joint_limits=PKG_LIMITS))
    assert arm.joint_names == ("turn", "lift", "wrist")
    np.testing.assert_allclose(arm.joint_limits, [[-1.6, 1.6], [-1.6, 1.6], [-2.0, 2.0]])
    # Moved so that the shoulder (turn and lift axes meet 0.33 m up the file) is at the origin.
    np.testing.assert_allclose(arm.end_effector([0, 0, 0]), [0, 0, 0.18], atol=1e-6)
    np.testing.assert_allclose(arm.end_effector([0, np.pi / 2, 0]), [0.18, 0, 0], atol=1e-6)
    out = arm.render([0.2, 0.3, 0.1])
    assert out.robot_mask.sum() > 50 and out.base_mask.sum() > 100
    pts = arm.surface_points([0.2, 0.3, 0.1], 500, rng=0)
    assert arm.inside([0.2, 0.3, 0.1], pts * 0.999).mean() > 0.6  # surface points sit on the link meshes
    assert not arm.inside([0.2, 0.3, 0.1], np.array([[0.0, 0.3, 0.0]]))[0]
    centre, radius = arm.workspace
    assert np.linalg.norm(pts, axis=1).max() <= radius
    # The pedestal stands on the floor: a pose that swings the link into it is invalid.
    assert arm.is_valid([0, 0, 0]) and not arm.is_valid([0, 1.6, 2.0])


def test_missing_mesh_unknown_joint_and_bad_limits_fail_with_one_line(files, tmp_path):
    broken = files["pkg"].parent / "broken.urdf"
    broken.write_text(files["pkg"].read_text().replace("package://toy_arm/meshes/link.stl", "package://toy_arm/nope.stl"))
    with pytest.raises(FileNotFoundError, match="nope.stl"):
        ArmSimulator(robot=RobotOptions(path=str(broken), joint_limits=PKG_LIMITS))
    rel = tmp_path / "rel.urdf"
    rel.write_text(files["pkg"].read_text().replace("package://toy_arm/meshes/", "../meshes/"))
    with pytest.raises(FileNotFoundError, match="pedestal.stl"):
        ArmSimulator(robot=RobotOptions(path=str(rel), joint_limits=PKG_LIMITS))
    with pytest.raises(ValueError, match="data.joints: no joint 'elbow'.*yaw, pitch"):
        ArmSimulator(robot=RobotOptions(path=str(files["urdf"]), joints=("yaw", "elbow")))
    with pytest.raises(ValueError, match=r"data.joint_limits\[1\].*lo < hi"):
        RobotOptions(path=str(files["urdf"]), joint_limits=((-1, 1), (0.5, 0.5)))
    with pytest.raises(FileNotFoundError, match="data.robot"):
        ArmSimulator(robot=RobotOptions(path=str(tmp_path / "none.urdf")))
    with pytest.raises(ValueError, match="unknown robot file type"):
        (tmp_path / "x.sdf").write_text("<sdf/>")
        ArmSimulator(robot=RobotOptions(path=str(tmp_path / "x.sdf")))


def test_relative_mesh_paths_and_package_dirs(files, tmp_path):
    rel = files["pkg"].parent / "rel.urdf"
    rel.write_text(files["pkg"].read_text().replace("package://toy_arm/meshes/", "../meshes/"))
    a = ArmSimulator(robot=RobotOptions(path=str(rel), joint_limits=PKG_LIMITS))
    # A copy of the URDF elsewhere finds its package through data.package_dirs.
    moved = tmp_path / "moved.urdf"
    moved.write_text(files["pkg"].read_text())
    b = ArmSimulator(robot=RobotOptions(path=str(moved), joint_limits=PKG_LIMITS,
                                        package_dirs=(str(files["dir"] / "ws" / "src"),)))
    np.testing.assert_array_equal(a.render([0.1, 0.2, 0.3]).robot_mask, b.render([0.1, 0.2, 0.3]).robot_mask)


def test_joint_subset_holds_the_others_at_rest(files):
    full = ArmSimulator(robot=RobotOptions(path=str(files["six"])))
    assert full.n_joints == 6
    sub = ArmSimulator(robot=RobotOptions(path=str(files["six"]), joints=("j2", "j1"),
                                          rest=(0.0, 0.0, 0.4, 0.0, -0.3, 0.0)))
    assert sub.n_joints == 2 and sub.joint_names == ("j2", "j1")
    np.testing.assert_allclose(sub.end_effector([0.5, 0.2]), full.end_effector([0.2, 0.5, 0.4, 0.0, -0.3, 0.0]),
                               atol=1e-6)
    assert full.sample_valid_poses(3, rng=0).shape == (3, 6)


def test_damage_variants_on_a_file_robot(files):
    opts = RobotOptions(path=str(files["pkg"]), joint_limits=PKG_LIMITS)
    q = [0.2, 0.3, 0.1]
    intact = ArmSimulator(robot=opts)
    variants = ("short_link", "bent_link", "no_end_effector")
    masks = {v: ArmSimulator(v, robot=opts).render(q).robot_mask for v in variants}
    base = intact.render(q).robot_mask
    for v, m in masks.items():
        assert (m != base).sum() > 10, v
    assert masks["no_end_effector"].sum() < base.sum() and masks["short_link"].sum() < base.sum()
    assert ArmSimulator("short_link", robot=opts).end_effector([0, 0, 0])[2] < intact.end_effector([0, 0, 0])[2]
    with pytest.raises(ValueError, match="data.variant_link: no link 'forearm'"):
        ArmSimulator("short_link", robot=RobotOptions(path=str(files["pkg"]), joint_limits=PKG_LIMITS,
                                                      variant_link="forearm"))


def test_default_arm_through_the_same_spec_function():
    spec = robot_spec(None)
    assert "<body name=\"link2\"" in spec.to_xml()
    arm = ArmSimulator(robot=options_from_config(mask_base=True))
    out = arm.render(np.zeros(4))
    assert out.base_mask.any() and (out.robot_mask & out.base_mask).sum() == out.base_mask.sum()
    assert not ArmSimulator().render(np.zeros(4)).robot_mask[out.base_mask].any()


def test_axes_meet():
    np.testing.assert_allclose(closest_point_of_axes([0, 0, 1], [0, 0, 1], [1, 0, 0.3], [1, 0, 0]), [0, 0, 0.3])
    assert closest_point_of_axes([0, 0, 0], [0, 0, 1], [0, 0.1, 0.3], [1, 0, 0]) is None

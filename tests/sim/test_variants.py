import math

import mujoco
import numpy as np
import pytest

from sim import VARIANTS, WORKSPACE_RADIUS, ArmSimulator, source_fingerprint
from sim.robot import RobotOptions, robot_xml

REST = np.zeros(4)
BENT = math.radians(30)


@pytest.fixture(scope="module")
def sims():
    out = {v: ArmSimulator(v) for v in VARIANTS}
    yield out
    for s in out.values():
        s.close()


def top_row(mask):
    return int(np.flatnonzero(mask.any(axis=1))[0])


def test_unknown_variant_lists_allowed():
    with pytest.raises(ValueError, match="intact, short_link, bent_link, no_end_effector"):
        ArmSimulator("broken_arm")


def test_variants_are_edits_of_one_source():
    """Every variant is the project's arm with one link edited: the same joints and camera, other geometry."""
    intact = mujoco.MjModel.from_xml_string(robot_xml())
    for v in VARIANTS[1:]:
        model = mujoco.MjModel.from_xml_string(robot_xml(RobotOptions(variant=v)))
        assert [model.joint(j).name for j in range(model.njnt)] == [intact.joint(j).name for j in range(intact.njnt)]
        np.testing.assert_allclose(model.cam_pos, intact.cam_pos)
        np.testing.assert_allclose(model.cam_quat, intact.cam_quat, atol=1e-9)
        assert model.ngeom != intact.ngeom or not np.allclose(model.geom_size, intact.geom_size), v


def test_source_fingerprint_is_stable():
    assert source_fingerprint() == source_fingerprint() and len(source_fingerprint()) == 16


def test_end_effector_at_rest(sims):
    np.testing.assert_allclose(sims["intact"].end_effector(REST), [0, 0, 0.26], atol=1e-7)
    np.testing.assert_allclose(sims["short_link"].end_effector(REST), [0, 0, 0.22], atol=1e-7)
    np.testing.assert_allclose(sims["no_end_effector"].end_effector(REST), [0, 0, 0.20], atol=1e-7)
    tip = [0.03 * math.sin(BENT), 0, 0.2 + 0.03 + 0.03 * math.cos(BENT)]
    np.testing.assert_allclose(sims["bent_link"].end_effector(REST), tip, atol=1e-7)


def test_bent_tip_matches_fk_of_an_equivalent_straight_link(sims):
    # Two 3 cm halves at 30 degrees: a straight 2 * 3 cm * cos(15 deg) link turned 15 degrees about joint3.
    length, turn = 0.06 * math.cos(BENT / 2), BENT / 2
    for q in ([0.4, 0.3, -0.2, 0.5], [-1.0, 0.8, 0.9, -1.2]):
        a1, a2, a3 = q[1], q[1] + q[2], q[1] + q[2] + q[3] + turn
        r = 0.1 * math.sin(a1) + 0.1 * math.sin(a2) + length * math.sin(a3)
        z = 0.1 * math.cos(a1) + 0.1 * math.cos(a2) + length * math.cos(a3)
        expected = [r * math.cos(q[0]), r * math.sin(q[0]), z]
        np.testing.assert_allclose(sims["bent_link"].end_effector(q), expected, atol=1e-6)
        assert not np.allclose(sims["bent_link"].end_effector(q), sims["intact"].end_effector(q), atol=1e-3)


def test_silhouettes_change_as_expected(sims, valid_poses):
    intact = sims["intact"].render(REST).robot_mask
    short = sims["short_link"].render(REST).robot_mask
    # 4 cm shorter at 1 m and 130.25 px/m: the top moves down about 5 px.
    assert top_row(short) - top_row(intact) == pytest.approx(0.04 * 130.25, abs=1.0)
    for q in [REST, *valid_poses[:4]]:
        full = sims["intact"].render(q).robot_mask
        missing = sims["no_end_effector"].render(q).robot_mask
        assert (missing <= full).all() and missing.sum() < full.sum()
    # Seen side-on (yaw 90 degrees puts the pitch plane in the image plane) the bend is plain to see.
    side = np.array([math.pi / 2, 0, 0, 0])
    bent = sims["bent_link"].render(side).robot_mask
    assert (bent != sims["intact"].render(side).robot_mask).sum() >= 10


def test_variants_render_dark_links_and_stay_in_workspace(sims, valid_poses):
    for v, sim in sims.items():
        centre, radius = sim.workspace
        assert radius <= WORKSPACE_RADIUS, v
        for q in valid_poses[:3]:
            out = sim.render(q)
            assert (out.rgb[out.robot_mask] < 0.35 * 255).all()
            assert (out.rgb[~out.geometry_mask] == 255).all()
            assert np.linalg.norm(sim.surface_points(q, 500, rng=0) - centre, axis=1).max() <= radius


def test_short_link_reaches_less(sims):
    reach = {v: sims[v].workspace[1] for v in VARIANTS}
    assert reach["short_link"] == pytest.approx(reach["intact"] - 0.04, abs=1e-9)
    assert reach["no_end_effector"] < reach["intact"]

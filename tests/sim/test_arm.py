import math
import multiprocessing as mp
import pickle

import numpy as np
import pytest
import torch
from scipy.ndimage import binary_dilation

from sim import JOINT_LIMITS, WORKSPACE_CENTER, WORKSPACE_RADIUS, ArmSimulator, sample_valid_poses

L1, L2, LE = 0.10, 0.10, 0.06
DARK = 0.35 * 255


def fk(q):
    """Hand-written forward kinematics of the intact arm's ee_tip."""
    a1, a2, a3 = q[1], q[1] + q[2], q[1] + q[2] + q[3]
    r = L1 * math.sin(a1) + L2 * math.sin(a2) + LE * math.sin(a3)
    z = L1 * math.cos(a1) + L2 * math.cos(a2) + LE * math.cos(a3)
    return np.array([r * math.cos(q[0]), r * math.sin(q[0]), z])


def pixel_of(arm, points):
    uv, _ = arm.camera.project(np.asarray(points, dtype=np.float64))
    return np.floor(uv[:, 1]).astype(int), np.floor(uv[:, 0]).astype(int)


def test_render_shapes_and_types(arm):
    out = arm.render(np.zeros(4))
    assert out.rgb.shape == (100, 100, 3) and out.rgb.dtype == np.uint8
    assert out.robot_mask.shape == (100, 100) and out.robot_mask.dtype == bool
    assert out.geometry_mask.dtype == bool and out.depth.dtype == np.float32
    assert 0.015 < out.robot_mask.mean() < 0.035


@pytest.mark.parametrize("resolution", [64, 100])
def test_surface_points_project_onto_the_mask(resolution, arm, valid_poses):
    sim = arm if resolution == 100 else ArmSimulator(resolution=resolution)
    exact, near = [], []
    for k, q in enumerate(valid_poses[:6]):
        out = sim.render(q)
        i, j = pixel_of(sim, sim.surface_points(q, 1000, rng=k))
        exact.append(out.robot_mask[i, j].mean())
        near.append(binary_dilation(out.robot_mask)[i, j].mean())
    # Faces seen edge-on project onto the silhouette's boundary, half of them just outside a pixel centre,
    # so exact hits stay near 85 % at any resolution; within one pixel they all land.
    assert min(near) >= 0.99
    assert np.mean(exact) >= 0.75


def test_every_robot_pixel_is_covered_by_points(arm, valid_poses):
    q = valid_poses[0]
    out = arm.render(q)
    hit = np.zeros_like(out.robot_mask)
    i, j = pixel_of(arm, arm.surface_points(q, 20000, rng=0))
    hit[i, j] = True
    assert binary_dilation(hit)[out.robot_mask].mean() == 1.0


def test_depth_of_the_front_face_and_background(arm):
    out = arm.render(np.zeros(4))
    # link1's front face is at x = 0.015 m, so its z-depth from the camera at x = 1 is 0.985 m.
    i, j = pixel_of(arm, [[0.015, 0.0, 0.05]])
    assert out.depth[i[0], j[0]] == pytest.approx(0.985, abs=1e-4)
    assert np.isinf(out.depth[~out.geometry_mask]).all()
    assert np.isfinite(out.depth[out.geometry_mask]).all()


def test_background_white_links_dark_base_bright(arm, valid_poses):
    for q in [np.zeros(4), *valid_poses[:4]]:
        out = arm.render(q)
        assert (out.rgb[~out.geometry_mask] == 255).all()
        assert (out.rgb[out.robot_mask] < DARK).all()
        base = out.geometry_mask & ~out.robot_mask
        assert base.sum() > 50
        assert (out.rgb[base].max(axis=1) > 200).all()
        # The colour threshold recovers the robot mask exactly on a white background (no anti-aliasing).
        np.testing.assert_array_equal(out.rgb.max(axis=2) < DARK, out.robot_mask)


def test_base_is_geometry_not_robot(arm):
    out = arm.render(np.zeros(4))
    i, j = pixel_of(arm, [[0.045, 0.0, -0.07]])
    assert out.geometry_mask[i[0], j[0]] and not out.robot_mask[i[0], j[0]]


@pytest.mark.parametrize(
    "q", [(0, 0, 0, 0), (0.3, 0.4, -0.5, 0.6), (-1.2, -0.8, 1.0, 1.5), (1.5, 1.5, -1.5, 0)]
)
def test_end_effector_matches_hand_fk(arm, q):
    ee = arm.end_effector(q)
    assert ee.shape == (3,) and ee.dtype == np.float32
    np.testing.assert_allclose(ee, fk(q), atol=1e-6)


def test_rest_end_effector():
    np.testing.assert_allclose(ArmSimulator().end_effector(np.zeros(4)), [0, 0, 0.26], atol=1e-7)


def test_collisions(arm):
    assert arm.is_valid(np.zeros(4))
    assert arm.is_valid([0.3, 0.5, 0.4, -0.3])
    assert arm.is_valid([0.0, math.pi / 2, 0.0, 0.0])  # link1 horizontal, clear of the ground
    assert arm.is_valid([0.0, 0.0, math.pi / 2, math.pi / 2])  # folded, but in the air
    assert not arm.is_valid([0.0, math.pi / 2, math.pi / 2, 0.0])  # link2 driven into the ground
    assert not arm.is_valid([1.0, math.pi / 2, 0.0, math.pi / 2])  # end-effector into the ground
    names = {n for pair in arm.collisions([1.0, math.pi / 2, 0.0, math.pi / 2]) for n in pair}
    assert names == {"ee_geom", "ground"}
    assert arm.collisions(np.zeros(4)) == []


def test_contact_rule(arm):
    body = {
        name: arm.model.body(name).id
        for name in ("world", "base", "turret", "link1", "link2", "end_effector")
    }
    bad = arm._bad_contact
    assert not bad(body["turret"], body["base"]) and not bad(body["link1"], body["link2"])
    assert not bad(body["world"], body["base"])
    assert bad(body["link1"], body["end_effector"]) and bad(body["turret"], body["link2"])
    assert bad(body["link1"], body["base"]) and bad(body["end_effector"], body["world"])


def test_inside(arm):
    q = np.array([0.0, math.pi / 2, 0.0, 0.0])  # link1 along +x
    pts = [[0.05, 0, 0], [0.05, 0.018, 0], [0.05, 0.02, 0], [0, 0, 0.05], [0.5, 0, 0]]
    np.testing.assert_array_equal(arm.inside(q, pts), [True, True, False, False, False])
    centres = arm.data.geom_xpos[arm.movable_geom_ids].copy()
    assert arm.inside(q, centres).all()
    assert not arm.inside(q, centres + [0, 0.1, 0]).any()
    with pytest.raises(ValueError, match="shape"):
        arm.inside(q, [0, 0, 0])


def test_sample_valid_poses():
    a = sample_valid_poses(40, rng=7)
    assert a.shape == (40, 4) and a.dtype == np.float32
    assert (a >= JOINT_LIMITS[:, 0] - 1e-6).all() and (a <= JOINT_LIMITS[:, 1] + 1e-6).all()
    sim = ArmSimulator()
    assert all(sim.is_valid(q) for q in a)
    np.testing.assert_array_equal(a, sample_valid_poses(40, rng=7))
    assert not np.array_equal(a, sample_valid_poses(40, rng=8))
    g1, g2 = torch.Generator().manual_seed(3), torch.Generator().manual_seed(3)
    np.testing.assert_array_equal(sim.sample_valid_poses(5, g1), sim.sample_valid_poses(5, g2))
    assert sim.sample_valid_poses(0).shape == (0, 4)


def test_surface_points_deterministic_and_in_workspace(arm, valid_poses):
    p = arm.surface_points(valid_poses[0], 500, rng=5)
    assert p.shape == (500, 3) and p.dtype == np.float32
    np.testing.assert_array_equal(p, arm.surface_points(valid_poses[0], 500, rng=5))
    centre, radius = arm.workspace
    np.testing.assert_array_equal(centre, WORKSPACE_CENTER)
    assert radius <= WORKSPACE_RADIUS
    for q in [np.zeros(4), *valid_poses]:
        d = np.linalg.norm(arm.surface_points(q, 2000, rng=1) - centre, axis=1)
        assert d.max() <= radius
    # The bound is tight: the straight arm reaches within 1 cm of it.
    assert np.linalg.norm(arm.surface_points(np.zeros(4), 20000, rng=2), axis=1).max() > radius - 0.01


@pytest.mark.parametrize(
    "q, match",
    [
        ((0, 0, 0), "shape"),
        ((0, 0, float("nan"), 0), "finite"),
        ((0, 2.0, 0, 0), r"q\[1\] = 2"),
        ((0, 0, 0, -1.6), r"\[-1.5708"),
        ("abcd", "q must"),
    ],
)
def test_bad_q_raises(arm, q, match):
    for call in (arm.render, arm.end_effector, arm.is_valid, lambda x: arm.surface_points(x, 10)):
        with pytest.raises(ValueError, match=match):
            call(q)


def test_float32_limits_accepted(arm):
    q = np.full(4, math.pi / 2, dtype=np.float32)  # 1.5707964 > pi / 2 in float64
    assert arm.end_effector(q).shape == (3,)


@pytest.mark.parametrize("resolution", [0, -5, 10.5, True, "100"])
def test_bad_resolution_raises(resolution):
    with pytest.raises(ValueError, match="resolution"):
        ArmSimulator(resolution=resolution)


def test_bad_arguments_raise(arm):
    with pytest.raises(ValueError, match="n must"):
        arm.surface_points(np.zeros(4), 0)
    with pytest.raises(ValueError, match="rng"):
        arm.surface_points(np.zeros(4), 5, rng="seed")
    with pytest.raises(ValueError, match="at least one"):
        arm.render_many([])


def test_resolution_64():
    sim = ArmSimulator(resolution=64)
    out = sim.render(np.zeros(4))
    assert out.rgb.shape == (64, 64, 3) and out.robot_mask.shape == (64, 64)
    assert sim.camera.intrinsics()[0] == pytest.approx(32 / math.tan(math.radians(21)))
    big = ArmSimulator(resolution=128).render(np.zeros(4)).robot_mask
    # Same silhouette at a different sampling: the covered fraction agrees up to pixel quantisation.
    assert out.robot_mask.mean() == pytest.approx(big.mean(), rel=0.2)


def test_render_many(arm, valid_poses):
    batch = arm.render_many(valid_poses[:3], progress=True)
    assert batch.rgb.shape == (3, 100, 100, 3) and batch.depth.shape == (3, 100, 100)
    np.testing.assert_array_equal(batch.robot_mask[1], arm.render(valid_poses[1]).robot_mask)


def test_pickle_round_trip(arm, valid_poses):
    back = pickle.loads(pickle.dumps(arm))
    np.testing.assert_array_equal(back.render(valid_poses[2]).rgb, arm.render(valid_poses[2]).rgb)
    back.close()


_FORKED: dict = {}


def _render_sum(q):
    return int(_FORKED["sim"].render(q).robot_mask.sum())


def test_renders_in_forked_worker_after_parent_rendered(arm, valid_poses):
    """A DataLoader-style fork: the child inherits a simulator whose renderer the parent already used."""
    expected = [int(arm.render(q).robot_mask.sum()) for q in valid_poses[:2]]
    _FORKED["sim"] = arm
    with mp.get_context("fork").Pool(1) as pool:
        got = pool.map_async(_render_sum, list(valid_poses[:2])).get(timeout=60)
    assert got == expected

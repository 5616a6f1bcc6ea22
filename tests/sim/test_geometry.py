import math

import numpy as np
import pytest

from sim.geometry import (
    BOX,
    CAPSULE,
    CYLINDER,
    SPHERE,
    sample_surface,
    sample_union_surface,
    signed_distance,
    surface_area,
    surface_normal,
)

EYE = np.eye(3)


@pytest.mark.parametrize(
    "gtype, size",
    [
        (SPHERE, (0.05, 0, 0)),
        (CAPSULE, (0.02, 0.05, 0)),
        (CYLINDER, (0.03, 0.04, 0)),
        (BOX, (0.01, 0.02, 0.03)),
    ],
)
def test_samples_lie_on_the_surface_with_outward_normals(gtype, size):
    size = np.array(size, dtype=np.float64)
    p = sample_surface(gtype, size, 2000, np.random.default_rng(0))
    np.testing.assert_allclose(signed_distance(gtype, size, p), 0.0, atol=1e-12)
    n = surface_normal(gtype, size, p)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0)
    np.testing.assert_allclose(signed_distance(gtype, size, p + 1e-4 * n), 1e-4, atol=1e-9)


def test_areas():
    assert surface_area(SPHERE, np.array([1.0, 0, 0])) == pytest.approx(4 * math.pi)
    assert surface_area(BOX, np.array([0.5, 1.0, 1.5])) == pytest.approx(2 * (1 * 2 + 2 * 3 + 1 * 3))
    assert surface_area(CYLINDER, np.array([1.0, 1.0, 0])) == pytest.approx(2 * math.pi * 2 + 2 * math.pi)
    assert surface_area(CAPSULE, np.array([1.0, 1.0, 0])) == pytest.approx(2 * math.pi * 2 + 4 * math.pi)


def test_box_faces_sampled_by_area():
    size = np.array([0.01, 0.02, 0.04])
    p = sample_surface(BOX, size, 60000, np.random.default_rng(1))
    on = [np.isclose(np.abs(p[:, k]), size[k]).mean() for k in range(3)]
    area = np.array([size[1] * size[2], size[0] * size[2], size[0] * size[1]])
    np.testing.assert_allclose(on, area / area.sum(), atol=0.01)


def test_capsule_side_share():
    r, h = 0.02, 0.05
    p = sample_surface(CAPSULE, np.array([r, h, 0]), 60000, np.random.default_rng(2))
    side = (np.abs(p[:, 2]) < h).mean()
    assert side == pytest.approx(4 * math.pi * r * h / (4 * math.pi * r * h + 4 * math.pi * r * r), abs=0.01)


def test_signed_distance_inside_outside():
    box = np.array([0.1, 0.2, 0.3])
    d = signed_distance(BOX, box, np.array([[0, 0, 0], [0.2, 0, 0], [0.2, 0.3, 0]]))
    np.testing.assert_allclose(d, [-0.1, 0.1, math.hypot(0.1, 0.1)])
    d = signed_distance(CYLINDER, np.array([0.1, 0.2, 0]), np.array([[0, 0, 0.25], [0.0, 0.05, 0]]))
    np.testing.assert_allclose(d, [0.05, -0.05])


def test_union_drops_hidden_parts_and_shared_faces():
    rng = np.random.default_rng(3)
    big, small = np.array([0.05, 0.05, 0.05]), np.array([0.01, 0.01, 0.01])
    types = np.array([BOX, BOX])
    # A small box inside a big one contributes nothing.
    p = sample_union_surface(types, np.stack([big, small]), np.zeros((2, 3)), np.stack([EYE, EYE]), 3000, rng)
    np.testing.assert_allclose(signed_distance(BOX, big, p), 0.0, atol=1e-12)
    # Two boxes stacked face to face are one 1 x 1 x 2 box: uniform density, nothing on the shared face.
    half = np.array([0.5, 0.5, 0.5])
    pos = np.array([[0, 0, -0.5], [0, 0, 0.5]])
    p = sample_union_surface(types, np.stack([half, half]), pos, np.stack([EYE, EYE]), 40000, rng)
    assert not (np.abs(p[:, 2]) < 1e-9).any()
    np.testing.assert_allclose(signed_distance(BOX, np.array([0.5, 0.5, 1.0]), p), 0.0, atol=1e-12)
    ends = np.isclose(np.abs(p[:, 2]), 1.0).mean()
    assert ends == pytest.approx(2 / 10, abs=0.01)


def test_union_uses_geom_rotation():
    rng = np.random.default_rng(4)
    rot = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]])  # 90 degrees about z: x extent becomes y extent
    size = np.array([[0.1, 0.01, 0.01]])
    p = sample_union_surface(np.array([BOX]), size, np.array([[1.0, 2.0, 3.0]]), rot[None], 500, rng)
    assert np.ptp(p[:, 1]) == pytest.approx(0.2, abs=0.01) and np.ptp(p[:, 0]) <= 0.02 + 1e-12


def test_unsupported_geom_raises():
    with pytest.raises(ValueError, match="not supported"):
        surface_area(7, np.zeros(3))

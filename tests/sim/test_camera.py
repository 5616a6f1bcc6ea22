import math
import pickle

import mujoco
import numpy as np
import pytest

from sim import DEFAULT_CAMERA, ArmSimulator, CameraSpec
from sim.variants import ARM_XML


def test_default_intrinsics_match_ffksm():
    fx, fy, cx, cy = DEFAULT_CAMERA.intrinsics()
    assert fx == pytest.approx(130.25, abs=0.01)
    assert fy == fx
    assert (cx, cy) == (50.0, 50.0)
    assert (DEFAULT_CAMERA.near, DEFAULT_CAMERA.far) == (0.6, 1.4)


def test_rotation_opengl_convention():
    R = DEFAULT_CAMERA.rotation()
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    # Looks along -z towards the origin; image up is world +z; image right is world +y.
    np.testing.assert_allclose(-R[:, 2], [-1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(R[:, 1], [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(R[:, 0], [0, 1, 0], atol=1e-12)


def test_spec_matches_mjcf_camera(arm):
    mujoco.mj_forward(arm.model, arm.data)
    np.testing.assert_allclose(arm.data.cam_xpos[0], DEFAULT_CAMERA.position, atol=1e-9)
    np.testing.assert_allclose(arm.data.cam_xmat[0].reshape(3, 3), DEFAULT_CAMERA.rotation(), atol=1e-9)
    assert arm.model.cam_fovy[0] == pytest.approx(42.0)
    # The MJCF file itself (not only the copy the simulator rewrites) holds the same camera.
    raw = mujoco.MjModel.from_xml_path(str(ARM_XML))
    d = mujoco.MjData(raw)
    mujoco.mj_forward(raw, d)
    np.testing.assert_allclose(d.cam_xmat[0].reshape(3, 3), DEFAULT_CAMERA.rotation(), atol=1e-9)
    assert DEFAULT_CAMERA.xyaxes() == "0 1 0 0 0 1"


def test_project_and_rays_are_inverse():
    cam = DEFAULT_CAMERA.with_resolution(64)
    uv, depth = cam.project(np.array([[0.0, 0.0, 0.0], [0.0, 0.1, 0.2]]))
    np.testing.assert_allclose(uv[0], [32, 32])
    assert depth[0] == pytest.approx(1.0)
    f = 32 / math.tan(math.radians(21))
    np.testing.assert_allclose(uv[1], [32 + f * 0.1, 32 - f * 0.2])
    dirs = cam.ray_directions()
    assert dirs.shape == (64, 64, 3)
    pts = np.asarray(cam.position) + 0.9 * dirs[[0, 10, 63], [5, 40, 63]]
    uv, _ = cam.project(pts)
    np.testing.assert_allclose(uv, [[5.5, 0.5], [40.5, 10.5], [63.5, 63.5]], atol=1e-9)


def test_rays_hit_what_the_renderer_shows():
    """Cast every pixel's ray with MuJoCo's own ray caster: same geom as the segmentation, same depth."""
    sim = ArmSimulator(resolution=32)
    q = np.array([0.7, 0.4, 0.5, -0.6])
    out = sim.render(q)
    dirs = sim.camera.ray_directions().reshape(-1, 3)
    geomid = np.zeros(1, dtype=np.int32)
    groups = np.array([1, 1, 1, 0, 0, 0], dtype=np.uint8)
    hit = np.full(len(dirs), -1)
    dist = np.full(len(dirs), np.inf)
    for k, d in enumerate(dirs):
        t = mujoco.mj_ray(sim.model, sim.data, np.asarray(sim.camera.position), d, groups, 1, -1, geomid)
        if t >= 0:
            hit[k], dist[k] = geomid[0], t
    hit = hit.reshape(32, 32)
    np.testing.assert_array_equal(hit >= 0, out.geometry_mask)
    robot = np.isin(hit, sim.movable_geom_ids)
    assert (robot == out.robot_mask).mean() == 1.0
    z = (dist * -(dirs @ sim.camera.rotation()[:, 2])).reshape(32, 32)
    np.testing.assert_allclose(out.depth[out.geometry_mask], z[out.geometry_mask], atol=2e-4)
    sim.close()


@pytest.mark.parametrize(
    "kwargs",
    [
        {"resolution": 0},
        {"resolution": 10.5},
        {"resolution": True},
        {"fovy_deg": 190},
        {"near": 2.0},
        {"position": (0, 0, 0)},
        {"up": (1, 0, 0)},
    ],
)
def test_bad_camera_raises(kwargs):
    with pytest.raises(ValueError):
        CameraSpec(**kwargs)


def test_camera_pickles():
    cam = CameraSpec(resolution=64)
    back = pickle.loads(pickle.dumps(cam))
    assert back == cam
    np.testing.assert_array_equal(back.rotation(), cam.rotation())

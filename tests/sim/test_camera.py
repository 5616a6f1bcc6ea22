import math
import pickle

import cv2
import mujoco
import numpy as np
import pytest
import torch

from sim import DEFAULT_CAMERA, ArmSimulator, CameraSpec
from sim.robot import ARM_XML


def _ffksm_rays_before(n: int) -> tuple[np.ndarray, np.ndarray]:
    """The rays the self-model cast before the cameras were merged (look-at, OpenGL axes), written out."""
    pos = np.array([1.0, 0.0, 0.0])
    forward = -pos / np.linalg.norm(pos)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    rot = np.stack([right, up, -forward], axis=1)
    f = (n / 2.0) / math.tan(math.radians(42.0) / 2.0)
    i, j = np.meshgrid(np.arange(n, dtype=np.float64), np.arange(n, dtype=np.float64), indexing="ij")
    d = np.stack([(j + 0.5 - n / 2) / f, -(i + 0.5 - n / 2) / f, -np.ones_like(i)], -1).reshape(-1, 3) @ rot.T
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    return np.broadcast_to(pos, d.shape).astype(np.float32), d.astype(np.float32)


def test_default_is_ffksms_camera():
    cam = CameraSpec()
    assert cam == DEFAULT_CAMERA == CameraSpec.look_at()
    fx, fy, cx, cy = cam.intrinsics()
    assert fx == pytest.approx(130.25, abs=0.01) and fy == fx
    assert (cx, cy, cam.width, cam.height) == (50.0, 50.0, 100, 100)
    assert (cam.near, cam.far) == (0.6, 1.4)
    assert cam.fovy_deg == 42.0
    assert cam.position == (1.0, 0.0, 0.0) and not cam.has_distortion
    assert cam.resolution == 100 and cam.with_resolution(64).resolution == 64
    with pytest.raises(ValueError, match="no single resolution"):
        _ = cam.replace(width=120).resolution


@pytest.mark.parametrize("n", [32, 100])
def test_default_rays_are_the_rays_of_before(n):
    o, d = CameraSpec().with_resolution(n).rays()
    o_ref, d_ref = _ffksm_rays_before(n)
    assert o.dtype == d.dtype == torch.float32 and d.shape == (n * n, 3)
    torch.testing.assert_close(d, torch.from_numpy(d_ref), atol=1e-6, rtol=0)
    torch.testing.assert_close(o, torch.from_numpy(o_ref), atol=0, rtol=0)


def test_rotation_conventions():
    R = DEFAULT_CAMERA.rotation_matrix()
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    # OpenCV: x right = world +y, y down = world -z, z forward = towards the origin (-x).
    np.testing.assert_allclose(R, [[0, 0, -1], [1, 0, 0], [0, -1, 0]], atol=1e-12)
    # MuJoCo/OpenGL: looks along -z, +y is image up.
    G = DEFAULT_CAMERA.gl_rotation()
    np.testing.assert_allclose(G[:, 1], [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(-G[:, 2], [-1, 0, 0], atol=1e-12)


def test_spec_matches_mjcf_camera(arm):
    mujoco.mj_forward(arm.model, arm.data)
    np.testing.assert_allclose(arm.data.cam_xpos[0], DEFAULT_CAMERA.position, atol=1e-9)
    np.testing.assert_allclose(arm.data.cam_xmat[0].reshape(3, 3), DEFAULT_CAMERA.gl_rotation(), atol=1e-9)
    assert arm.model.cam_fovy[0] == 42.0 and arm.model.cam_sensorsize[0].tolist() == [0.0, 0.0]
    # The MJCF file itself (not only the copy the simulator rewrites) holds the same camera.
    raw = mujoco.MjModel.from_xml_path(str(ARM_XML))
    d = mujoco.MjData(raw)
    mujoco.mj_forward(raw, d)
    np.testing.assert_allclose(d.cam_xmat[0].reshape(3, 3), DEFAULT_CAMERA.gl_rotation(), atol=1e-9)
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
    # torch in, torch out
    uv_t, depth_t = cam.project(torch.from_numpy(pts).float())
    assert isinstance(uv_t, torch.Tensor) and uv_t.dtype == torch.float32
    np.testing.assert_allclose(uv_t.numpy(), uv, atol=1e-4)


def test_general_pinhole_rays_and_projection_agree():
    cam = CameraSpec(fx=90.0, fy=70.0, cx=20.0, cy=31.0, width=48, height=40).replace(
        rotation=CameraSpec.look_at((0.9, 0.3, 0.2)).rotation, position=(0.9, 0.3, 0.2)
    )
    o, d = cam.rays()
    uv, depth = cam.project((o + 0.8 * d).double().numpy())
    v, u = np.meshgrid(np.arange(40) + 0.5, np.arange(48) + 0.5, indexing="ij")
    np.testing.assert_allclose(uv, np.stack([u.ravel(), v.ravel()], 1), atol=1e-4)
    assert (depth > 0).all()


def test_square_mapping_of_a_640x480_camera():
    cam = CameraSpec(fx=600.0, fy=610.0, cx=330.0, cy=235.0, width=640, height=480)
    assert cam.square_crop() == (0, 80, 480)
    sq = cam.with_resolution(120)
    s = 120 / 480
    assert (sq.width, sq.height) == (120, 120)
    assert sq.intrinsics() == pytest.approx((600 * s, 610 * s, (330 - 80) * s, 235 * s))
    # A world point lands on the same place of the crop, scaled.
    pts = np.array([[0.05, -0.1, 0.07], [0.0, 0.0, 0.0]])
    uv_full, _ = cam.project(pts)
    uv_sq, _ = sq.project(pts)
    np.testing.assert_allclose(uv_sq, (uv_full - [80, 0]) * s, atol=1e-9)


def _rays_against_mujoco(sim: ArmSimulator, q: np.ndarray, depth_atol: float = 2e-4) -> None:
    out = sim.render(q)
    n = sim.resolution
    dirs = sim.camera.ray_directions().reshape(-1, 3)
    geomid = np.zeros(1, dtype=np.int32)
    groups = np.array([1, 1, 1, 0, 0, 0], dtype=np.uint8)
    hit = np.full(len(dirs), -1)
    dist = np.full(len(dirs), np.inf)
    for k, d in enumerate(dirs):
        t = mujoco.mj_ray(sim.model, sim.data, np.asarray(sim.camera.position), d, groups, 1, -1, geomid)
        if t >= 0:
            hit[k], dist[k] = geomid[0], t
    hit = hit.reshape(n, n)
    assert (hit >= 0).sum() > 20
    assert ((hit >= 0) == out.geometry_mask).mean() >= 0.998  # a pixel centre grazing an edge may differ
    robot = np.isin(hit, sim.movable_geom_ids)
    assert (robot == out.robot_mask).mean() >= 0.998
    z = (dist * (dirs @ sim.camera.forward)).reshape(n, n)
    both = out.geometry_mask & (hit >= 0)
    # MuJoCo draws round geoms tessellated and casts rays at the exact shape: sub-mm apart on some faces.
    np.testing.assert_allclose(out.depth[both], z[both], atol=depth_atol)
    assert np.median(np.abs(out.depth[both] - z[both])) < 1e-5


def test_rays_hit_what_the_renderer_shows():
    """Cast every pixel's ray with MuJoCo's own ray caster: same geom as the segmentation, same depth."""
    sim = ArmSimulator(resolution=32)
    _rays_against_mujoco(sim, np.array([0.7, 0.4, 0.5, -0.6]))
    sim.close()


def test_a_general_pinhole_renders_as_its_rays_say():
    """Non-square pixels and an off-centre principal point, rendered through MuJoCo's intrinsics."""
    base = CameraSpec.look_at((0.95, 0.25, 0.15), target=(0.0, 0.0, 0.12))
    cam = base.replace(fx=base.fx * 1.1, fy=base.fy * 0.8, cx=46.0, cy=55.0)
    sim = ArmSimulator(resolution=40, camera=cam)
    assert not sim.camera.is_square_pixel_centred and sim.model.cam_sensorsize[0].tolist() == [40.0, 40.0]
    _rays_against_mujoco(sim, np.array([0.3, -0.5, 0.9, 0.2]), depth_atol=1.5e-3)
    sim.close()


def test_principal_point_shift_moves_the_render_by_whole_pixels():
    q = np.array([0.7, 0.4, 0.5, -0.6])
    ref = ArmSimulator(resolution=48).render(q).geometry_mask
    cam = CameraSpec().with_resolution(48)
    shifted = ArmSimulator(resolution=48, camera=cam.replace(cx=cam.cx + 5, cy=cam.cy - 3)).render(q)
    np.testing.assert_array_equal(shifted.geometry_mask[:45, 5:], ref[3:, :43])


@pytest.mark.parametrize(
    "kwargs",
    [
        {"width": 0},
        {"height": 10.5},
        {"width": True},
        {"fx": 0.0},
        {"fy": -3.0},
        {"cx": float("nan")},
        {"near": 2.0},
        {"rotation": ((1, 0, 0), (0, 1, 0), (0, 0, 1.1))},
        {"rotation": ((1, 0, 0), (0, 1, 0), (0, 0, -1))},
        {"position": (0, 0)},
        {"distortion": (0.1, 0.0)},
    ],
)
def test_bad_camera_raises(kwargs):
    with pytest.raises(ValueError):
        CameraSpec(**kwargs)


@pytest.mark.parametrize(
    "kwargs", [{"fovy_deg": 190}, {"position": (0, 0, 0)}, {"up": (1, 0, 0), "position": (1, 0, 0)}]
)
def test_bad_look_at_raises(kwargs):
    with pytest.raises(ValueError):
        CameraSpec.look_at(**kwargs)


def test_camera_pickles():
    cam = CameraSpec().with_resolution(64)
    back = pickle.loads(pickle.dumps(cam))
    assert back == cam
    np.testing.assert_array_equal(back.rotation_matrix(), cam.rotation_matrix())


def test_distorted_projection_is_opencvs():
    cam = CameraSpec.look_at((0.95, 0.2, 0.1), width=160, height=120).replace(
        cx=83.0, cy=57.5, distortion=(-0.3, 0.1, 0.002, -0.001, 0.02)
    )
    pts = ArmSimulator(resolution=16).surface_points(np.zeros(4), 50, rng=1).astype(np.float64)
    uv, _ = cam.project(pts, distort=True)
    r = cam.rotation_matrix().T  # world -> camera
    rvec, _ = cv2.Rodrigues(r)
    tvec = -r @ np.asarray(cam.position)
    ref, _ = cv2.projectPoints(pts, rvec, tvec, cam.opencv_matrix(), np.asarray(cam.distortion))
    np.testing.assert_allclose(uv, ref.reshape(-1, 2) + 0.5, atol=1e-9)  # OpenCV counts from pixel centres
    ideal, _ = cam.project(pts)
    assert np.abs(ideal - uv).max() > 0.5  # the lens model moved them

"""The camera YAML (selfmodel-camera/1): reading, writing, one-line errors, and the rays it gives."""

import math

import numpy as np
import pytest
import torch
import yaml

from sim.camera import CameraSpec
from sim.camera_file import camera_from_config, camera_to_mapping, load_camera, save_camera

FFKSM_F = 50.0 / math.tan(math.radians(42.0) / 2.0)


def _ffksm_yaml(**changes) -> dict:
    """FFKSM's camera written as a calibration would write it (OpenCV's pixel-centre principal point)."""
    data = {
        "format": "selfmodel-camera/1",
        "width": 100,
        "height": 100,
        "fx": FFKSM_F,
        "fy": FFKSM_F,
        "cx": 49.5,
        "cy": 49.5,
        "distortion": [0.0, 0.0, 0.0, 0.0, 0.0],
        "rotation": [[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0]],
        "translation": [1.0, 0.0, 0.0],
        "rms_reprojection_px": 0.3,
    }
    data.update(changes)
    return data


def _write(tmp_path, data, name="cam.yaml"):
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data))
    return path


def _corner_angle(dirs: torch.Tensor, n: int) -> float:
    """Angle (rad) between the rays of the top-left and bottom-right pixels."""
    a, b = dirs[0].double(), dirs[n * n - 1].double()
    return float(torch.arccos((a * b).sum().clamp(-1, 1)))


def test_a_yaml_of_the_default_camera_gives_the_default_rays_exactly(tmp_path):
    cam = load_camera(_write(tmp_path, _ffksm_yaml()))
    assert cam == CameraSpec()
    o, d = cam.rays()
    o_ref, d_ref = CameraSpec().rays()
    assert torch.equal(o, o_ref) and torch.equal(d, d_ref)


def test_moving_the_camera_10_cm_moves_every_ray_origin_and_nothing_else(tmp_path):
    cam = load_camera(_write(tmp_path, _ffksm_yaml(translation=[1.1, 0.0, 0.0])))
    o, d = cam.rays()
    o_ref, d_ref = CameraSpec().rays()
    assert torch.equal(d, d_ref)
    torch.testing.assert_close(o - o_ref, torch.tensor([0.1, 0.0, 0.0]).expand_as(o), atol=1e-7, rtol=0)
    centre = 50 * 100 + 50  # the pixel just below-right of the optical axis
    torch.testing.assert_close(o[centre], torch.tensor([1.1, 0.0, 0.0]))
    # 1.1 m from the origin: near/far follow the camera (distance -/+ 0.4 m).
    assert (cam.near, cam.far) == pytest.approx((0.7, 1.5))
    # Sideways by 10 cm (+y, the image's right): the base origin appears f * 0.1 px left of the centre.
    side = load_camera(_write(tmp_path, _ffksm_yaml(translation=[1.0, 0.1, 0.0])))
    uv, depth = side.project(np.zeros((1, 3)))
    np.testing.assert_allclose(uv[0], [50.0 - FFKSM_F * 0.1, 50.0], atol=1e-9)
    assert depth[0] == pytest.approx(1.0)


def test_doubling_the_focal_length_narrows_the_corner_rays_as_predicted(tmp_path):
    cam = load_camera(_write(tmp_path, _ffksm_yaml(fx=2 * FFKSM_F, fy=2 * FFKSM_F)))
    _o, d = cam.rays()
    _o, d_ref = CameraSpec().rays()
    for f, dirs in ((FFKSM_F, d_ref), (2 * FFKSM_F, d)):
        a = 49.5 / f  # the corner pixel centres sit at (+-a, +-a) in normalised coordinates
        assert _corner_angle(dirs, 100) == pytest.approx(math.acos((1 - 2 * a * a) / (1 + 2 * a * a)), abs=1e-6)
    # The optical axis (between the four centre pixels) is unchanged: the mean of their rays.
    centre = [49 * 100 + 49, 49 * 100 + 50, 50 * 100 + 49, 50 * 100 + 50]
    axis = d[centre].mean(0)
    torch.testing.assert_close(axis / axis.norm(), torch.tensor([-1.0, 0.0, 0.0]), atol=1e-7, rtol=0)


def test_save_and_load_round_trip(tmp_path):
    cam = CameraSpec(fx=612.3, fy=608.9, cx=321.7, cy=238.2, width=640, height=480,
                     distortion=(-0.21, 0.05, 0.001, -0.002, 0.01)).replace(
        rotation=CameraSpec.look_at((0.9, 0.3, 0.25)).rotation, position=(0.9, 0.3, 0.25))
    path = save_camera(cam, tmp_path / "sub" / "cam.yaml", rms_reprojection_px=0.21)
    back = load_camera(path)
    for key in ("fx", "fy", "cx", "cy", "width", "height", "near", "far"):
        assert getattr(back, key) == pytest.approx(getattr(cam, key), abs=1e-12)
    np.testing.assert_allclose(back.rotation_matrix(), cam.rotation_matrix(), atol=1e-15)
    assert back.distortion == cam.distortion and back.position == cam.position
    data = yaml.safe_load(path.read_text())
    assert data["format"] == "selfmodel-camera/1" and data["cx"] == pytest.approx(321.2)
    assert data["rms_reprojection_px"] == 0.21 and data["near"] == 0.6  # 0.98 m away: not the default range
    assert "near" not in camera_to_mapping(CameraSpec())
    assert not list(path.parent.glob("*.tmp"))  # atomic: nothing left behind
    assert camera_to_mapping(cam.replace(near=0.3, far=2.0))["near"] == 0.3


def test_yaml_overrides_of_the_depth_range(tmp_path):
    cam = load_camera(_write(tmp_path, _ffksm_yaml(near=0.5, far=1.6)))
    assert (cam.near, cam.far) == (0.5, 1.6)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"fx": 0.0}, "fx must be > 0"),
        ({"fy": -600.0}, "fy must be > 0"),
        ({"format": "selfmodel-camera/2"}, "format must be 'selfmodel-camera/1'"),
        ({"rotation": [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.1, 1.0]]}, "rotation: .*orthonormal"),
        ({"rotation": [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]]}, "determinant"),
        ({"rotation": [[1.0, 0.0], [0.0, 1.0]]}, "rotation must be a 3x3 matrix"),
        ({"width": 0}, "width must be a positive integer"),
        ({"distortion": [0.1, 0.2]}, r"distortion must be 5 numbers"),
        ({"translation": [1.0, "x", 0.0]}, "translation must be 3 numbers"),
        ({"cx": "middle"}, "cx must be a finite number"),
        ({"near": 2.0, "far": 1.0}, "near must be < far"),
        ({"focal": 3.0}, "unknown key 'focal'"),
    ],
)
def test_bad_values_fail_with_one_line_naming_the_file_and_key(tmp_path, change, message):
    path = _write(tmp_path, _ffksm_yaml(**change))
    with pytest.raises(ValueError, match=message) as info:
        load_camera(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)


@pytest.mark.parametrize("key", ["fy", "rotation", "translation", "distortion", "format"])
def test_a_missing_key_is_named(tmp_path, key):
    data = _ffksm_yaml()
    del data[key]
    with pytest.raises(ValueError, match=f"missing key '{key}'"):
        load_camera(_write(tmp_path, data))


def test_a_missing_file_and_broken_yaml_are_one_line(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.yaml does not exist"):
        load_camera(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("fx: [1, 2\n")
    with pytest.raises(ValueError, match="is not valid YAML") as info:
        load_camera(bad)
    assert "\n" not in str(info.value)
    with pytest.raises(ValueError, match="expected a mapping"):
        load_camera(_write(tmp_path, [1, 2, 3], "list.yaml"))


def test_config_values_name_the_config_key(tmp_path):
    assert camera_from_config(None) is None
    assert camera_from_config(str(_write(tmp_path, _ffksm_yaml()))) == CameraSpec()
    assert camera_from_config(_ffksm_yaml()) == CameraSpec()
    with pytest.raises(FileNotFoundError, match=r"^data.camera: camera file .*missing.yaml does not exist"):
        camera_from_config(str(tmp_path / "missing.yaml"))
    with pytest.raises(ValueError, match=r"^data.camera: camera file .*: fx must be > 0"):
        camera_from_config(str(_write(tmp_path, _ffksm_yaml(fx=-1.0))))
    with pytest.raises(ValueError, match="data.camera must be null"):
        camera_from_config(42)

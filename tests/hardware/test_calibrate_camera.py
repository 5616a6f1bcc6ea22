"""Camera calibration on synthetic ChArUco views rendered by MuJoCo with a known camera."""

import io
import math

import numpy as np
import pytest
import torch
import yaml
from PIL import Image

import sim  # noqa: F401 - sets MUJOCO_GL; mujoco itself is imported after it, inside BoardScene
from hardware.calibrate_camera import main as calibrate_main
from hardware.charuco import BoardSpec
from sim.camera_file import load_camera

W, H, FOVY = 640, 480, 45.0
PX, MARGIN = 100, 50  # texture pixels per square and white margin
SPEC = BoardSpec()
# the camera, known: 0.7 m from the base's origin, looking at it from the front and above
CAM_POS = np.array([0.55, 0.08, 0.45])


def _look_at(pos, target):
    back = pos - target
    z = back / np.linalg.norm(back)
    x = np.cross([0, 0, 1.0], z)
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z], axis=1)  # MuJoCo/OpenGL camera axes in the world


def _rot(axis, deg):
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    t = math.radians(deg)
    return np.eye(3) + math.sin(t) * k + (1 - math.cos(t)) * k @ k


class BoardScene:
    """A textured board (box) that can be placed anywhere, seen by a fixed known camera."""

    def __init__(self):
        import mujoco  # after sim (MUJOCO_GL)

        self.mj = mujoco
        img = SPEC.image(PX, MARGIN)
        buf = io.BytesIO()
        Image.fromarray(img).convert("RGB").save(buf, "PNG")
        self.sx = img.shape[1] / PX * SPEC.square / 2
        self.sy = img.shape[0] / PX * SPEC.square / 2
        r = _look_at(CAM_POS, np.array([0.0, 0.0, 0.05]))
        xyaxes = " ".join(f"{v:.10f}" for v in np.concatenate([r[:, 0], r[:, 1]]))
        xml = f"""<mujoco><asset><texture name="b" type="2d" file="board.png"/>
        <material name="m" texture="b" emission="1" specular="0" shininess="0"/></asset>
        <visual><global offwidth="{W}" offheight="{H}"/><quality offsamples="8"/>
        <headlight ambient="1 1 1" diffuse="0 0 0" specular="0 0 0"/></visual>
        <worldbody><body name="board" mocap="true"><geom type="box" size="{self.sx} {self.sy} 0.001" material="m"/>
        </body><camera name="c" pos="{' '.join(map(str, CAM_POS))}" xyaxes="{xyaxes}" fovy="{FOVY}"/>
        </worldbody></mujoco>"""
        self.model = mujoco.MjModel.from_xml_string(xml, {"board.png": buf.getvalue()})
        self.data = mujoco.MjData(self.model)
        self.renderer = mujoco.Renderer(self.model, H, W)
        self.cam_rotation_cv = r @ np.diag([1.0, -1.0, -1.0])  # OpenGL camera axes -> OpenCV's

    def board_frame_in_body(self):
        """(R, t) of the OpenCV board frame in the box body: origin at the outer top-left chessboard corner
        (texture row 0 is at +y), x = +x, y = -y, z = -z, on the top face."""
        m = MARGIN / PX * SPEC.square
        return np.diag([1.0, -1.0, -1.0]), np.array([-self.sx + m, self.sy - m, 0.001])

    def render(self, rotation, position):
        quat = np.zeros(4)
        self.mj.mju_mat2Quat(quat, np.asarray(rotation, float).reshape(-1))
        self.data.mocap_pos[0], self.data.mocap_quat[0] = position, quat
        self.mj.mj_forward(self.model, self.data)
        self.renderer.update_scene(self.data, camera="c")
        return np.ascontiguousarray(self.renderer.render()[:, :, ::-1])  # BGR like a camera

    def close(self):
        self.renderer.close()


@pytest.fixture(scope="module")
def views(tmp_path_factory):
    scene = BoardScene()
    folder = tmp_path_factory.mktemp("views")
    target = np.array([0.0, 0.0, 0.05])
    towards_cam = _look_at(CAM_POS, target)  # box z towards the camera: face-on
    tilts = [((1, 0, 0), 30), ((1, 0, 0), -30), ((0, 1, 0), 30), ((0, 1, 0), -30), ((1, 1, 0), 35),
             ((1, -1, 0), -35), ((0, 0, 1), 20), ((1, 0.3, 0), 45)]
    shifts = [(0, 0, 0), (0.06, 0, 0.03), (-0.05, 0.04, 0), (0, -0.05, 0.04), (0.04, 0.05, -0.02),
              (-0.04, -0.04, 0.02), (0.1, 0, 0), (-0.06, 0, -0.03)]
    for k, ((axis, deg), shift) in enumerate(zip(tilts, shifts, strict=True)):
        rot = towards_cam @ _rot(axis, deg)
        Image.fromarray(scene.render(rot, target + np.asarray(shift))[:, :, ::-1]).save(folder / f"v{k}.png")
    # the pose view: the board lying flat, face up, at a known place on the base
    r_body = np.eye(3)
    t_body = np.array([0.05, 0.0, 0.0])
    Image.fromarray(scene.render(r_body, t_body)[:, :, ::-1]).save(folder / "pose.png")
    rb, tb = scene.board_frame_in_body()
    # the default board_pose of conf/hardware/calibrate_camera.yaml: upright against the base, facing +x
    r_default = np.array([[0, 0, -1], [1, 0, 0], [0, -1, 0]], float)
    r_up = r_default @ rb.T
    Image.fromarray(scene.render(r_up, np.array([0.06, -0.14, 0.10]) - r_up @ tb)[:, :, ::-1]).save(
        folder / "pose_default.png")
    truth = {"r_base_from_board": r_body @ rb, "t_base_from_board": r_body @ tb + t_body,
             "rotation": scene.cam_rotation_cv, "fy": (H / 2) / math.tan(math.radians(FOVY) / 2)}
    scene.close()
    return folder, truth


def test_calibration_recovers_the_known_camera(views, tmp_path, capsys):
    folder, truth = views
    out = tmp_path / "camera.yaml"
    pose = truth["t_base_from_board"].tolist()
    rot = truth["r_base_from_board"].tolist()
    calib_main([f"images={folder}", f"pose_image={folder / 'pose.png'}", f"out={out}",
                f"board_pose.position={pose}", f"board_pose.rotation={rot}"])
    calib = load_camera(out)
    assert (calib.width, calib.height) == (W, H)
    assert abs(calib.fx / truth["fy"] - 1) < 0.01 and abs(calib.fy / truth["fy"] - 1) < 0.01
    assert np.linalg.norm(np.asarray(calib.position) - CAM_POS) < 0.005
    cos = (np.trace(calib.rotation_matrix().T @ truth["rotation"]) - 1) / 2
    assert math.degrees(math.acos(min(1.0, cos))) < 0.5
    assert yaml.safe_load(out.read_text())["rms_reprojection_px"] < 0.5
    assert "residual" in capsys.readouterr().out
    text = out.read_text()
    assert "format: selfmodel-camera/1" in text and not list(tmp_path.glob(".*tmp"))


calib_main = calibrate_main


def test_default_board_pose_is_the_documented_upright_placement(views, tmp_path):
    folder, truth = views
    out = tmp_path / "camera.yaml"
    calibrate_main([f"images={folder}", f"pose_image={folder / 'pose_default.png'}", f"out={out}"])
    calib = load_camera(out)
    assert np.linalg.norm(np.asarray(calib.position) - CAM_POS) < 0.005
    cos = (np.trace(calib.rotation_matrix().T @ truth["rotation"]) - 1) / 2
    assert math.degrees(math.acos(min(1.0, cos))) < 0.5


def test_board_prints_at_true_size(tmp_path):
    png = calibrate_main([f"print={tmp_path / 'board.png'}", "print_dpi=100", "board.square=0.0254",
                           "board.marker=0.019"])
    with Image.open(png) as im:
        assert im.size == (7 * 100 + 100, 5 * 100 + 100)  # 100 px per 1-inch square + half-square margins
        assert round(im.info["dpi"][0]) == 100
    pdf = calibrate_main([f"print={tmp_path / 'board.pdf'}"])
    assert pdf.read_bytes()[:4] == b"%PDF"


def test_calibration_errors_are_one_line(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        calibrate_main([f"images={tmp_path}", f"pose_image={tmp_path / 'p.png'}"])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "holds no" in err[0]


def test_the_calibrated_yaml_gives_the_self_model_the_true_camera_rays(views, tmp_path, sim_recording):
    from selfmodel.data.recorded import RecordedDataModule
    from sim.camera import CameraSpec

    folder, truth = views
    out = tmp_path / "camera.yaml"
    calibrate_main([f"images={folder}", f"pose_image={folder / 'pose_default.png'}", f"out={out}"])
    f = truth["fy"]
    true_camera = CameraSpec(fx=f, fy=f, cx=W / 2, cy=H / 2, width=W, height=H, rotation=truth["rotation"],
                             position=CAM_POS).with_resolution(32)
    dm = RecordedDataModule(str(sim_recording), resolution=32, progress=False, camera=str(out))  # data.camera=
    origins, dirs = dm.camera.rays()
    true_origins, true_dirs = true_camera.rays()
    assert float((origins - true_origins).norm(dim=1).max()) < 0.005
    angle = torch.rad2deg(torch.acos((dirs * true_dirs).sum(dim=1).clamp(max=1.0)))
    assert float(angle.max()) < 0.5  # every pixel's ray within half a degree of the true camera's
    _, default_dirs = CameraSpec().with_resolution(32).rays()
    assert float(torch.rad2deg(torch.acos((dirs * default_dirs).sum(dim=1).clamp(max=1.0))).min()) > 5.0

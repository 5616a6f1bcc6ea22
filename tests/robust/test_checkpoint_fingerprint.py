"""A result is only ever written for the robot, joints, camera and data a self-model was trained on: the checkpoint
holds their fingerprint, and scoring it (or resuming or fine-tuning from it) on other data is refused in one line
naming ``ckpt_path`` and what differs, before any frame is rendered. Scoring on a damaged variant of the same arm
(what the damage experiment does) is allowed when asked for: ``ckpt_on_damaged=true``."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from selfmodel.data.export_npz import main as export_npz
from selfmodel.run.evaluate import evaluate
from selfmodel.run.train import train
from selfmodel.training.checkpoints import CHECKPOINT_KEY
from sim.camera import CameraSpec
from sim.camera_file import save_camera
from tests.helpers import TINY, compose_config
from tests.robust.robots import three_joint_urdf, two_joint_urdf

ROOT = Path(__file__).resolve().parents[2]
FAST = [*TINY, "trainer.max_steps=2", "model.evaluation.n_3d_poses=0", "model.evaluation.n_picture_poses=0"]


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """Checkpoints of three robots: the project's 4-joint arm, a 2-joint and a 3-joint URDF arm."""
    root = tmp_path_factory.mktemp("fingerprint")
    cache = root / "cache"
    out = {}
    for name, robot in (("arm", None), ("two", two_joint_urdf(root)), ("three", three_joint_urdf(root))):
        extra = [] if robot is None else [f"data.robot={robot}"]
        train(compose_config(root / name, cache, FAST + extra))
        out[name] = root / name / "checkpoints" / "last.ckpt"
    return root, cache, out


def _score(tmp_path, cache, ckpt, *extra):
    return evaluate(compose_config(tmp_path / "score", cache, [*FAST, f"ckpt_path={ckpt}", *extra]))


def test_the_checkpoint_holds_the_robot_joints_camera_and_data_kind(trained):
    _, _, ckpts = trained
    fp = torch.load(ckpts["two"], map_location="cpu", weights_only=False)[CHECKPOINT_KEY]["fingerprint"]
    assert fp["data"] == "sim" and fp["joints"] == ["yaw", "pitch"] and fp["variant"] == "intact"
    assert len(fp["robot"]) == 16 and fp["joint_limits"] == [[-1.570796, 1.570796]] * 2
    assert fp["camera"]["width"] == 32 and fp["camera"]["position"] == [1.0, 0.0, 0.0]


@pytest.mark.parametrize("robot", ["two", "three"])
def test_a_checkpoint_of_another_robot_is_refused_naming_ckpt_path_and_the_joints(tmp_path, trained, robot):
    _, cache, ckpts = trained
    with pytest.raises(ValueError) as info:
        _score(tmp_path, cache, ckpts[robot])
    text = str(info.value)
    assert "\n" not in text and text.startswith(f"ckpt_path={ckpts[robot]} was trained on other data than")
    n = {"two": 2, "three": 3}[robot]
    assert f"joints: {n} in the checkpoint" in text and "4 here" in text and "robot:" in text
    assert "data.robot=" in text  # the override that scores it on its own robot
    assert not (tmp_path / "score" / "metrics.json").exists()


def test_another_camera_resolution_or_data_kind_is_refused(tmp_path, trained):
    root, cache, ckpts = trained
    camera = save_camera(CameraSpec.look_at(position=(1.2, 0.0, 0.0)), tmp_path / "camera.yaml")  # 20 cm back
    with pytest.raises(ValueError, match=rf"^ckpt_path={ckpts['arm']} was trained on other data .*camera: "):
        _score(tmp_path, cache, ckpts["arm"], f"data.camera={camera}")
    with pytest.raises(ValueError, match=r"camera: 32x32 px in the checkpoint, 48x48 here.*data.resolution=32"):
        _score(tmp_path, cache, ckpts["arm"], "data.resolution=48")
    npz = tmp_path / "arm.npz"
    assert export_npz([f"out={npz}", "data.resolution=32", "data.n_train=6", "data.n_val=2", "data.n_test=2",
                       f"paths.cache_dir={cache}"]) == 0
    file_data = [o for o in FAST if not o.startswith("data.n_")]
    with pytest.raises(ValueError, match=r"data: sim in the checkpoint, npz here"):
        evaluate(compose_config(tmp_path / "score", cache, [*file_data, "data=npz", f"data.path={npz}",
                                                            f"ckpt_path={ckpts['arm']}"]))


def test_a_damaged_variant_is_scored_only_when_asked(tmp_path, trained):
    _, cache, ckpts = trained
    with pytest.raises(ValueError, match=r"variant: intact in the checkpoint, short_link here.*ckpt_on_damaged=true"):
        _score(tmp_path, cache, ckpts["arm"], "data.variant=short_link")
    metrics = _score(tmp_path, cache, ckpts["arm"], "data.variant=short_link", "ckpt_on_damaged=true")
    assert json.loads((tmp_path / "score" / "metrics.json").read_text()) == metrics
    with pytest.raises(ValueError, match=r"joints: 2 in the checkpoint"):  # the opt-in is for the variant only
        _score(tmp_path / "again", cache, ckpts["two"], "data.variant=short_link", "ckpt_on_damaged=true")


def test_resuming_or_fine_tuning_on_another_robot_is_refused(tmp_path, trained):
    _, cache, ckpts = trained
    cfg = compose_config(tmp_path / "tune", cache, [*FAST, f"ckpt_path={ckpts['two']}"])
    with pytest.raises(ValueError, match=rf"^ckpt_path={ckpts['two']} was trained on other data"):
        train(cfg)
    assert not (tmp_path / "tune" / "checkpoints").exists()


def test_evaluate_py_refuses_in_one_line(tmp_path, trained):
    _, cache, ckpts = trained
    res = subprocess.run([sys.executable, str(ROOT / "evaluate.py"), *FAST, f"ckpt_path={ckpts['two']}",
                          f"paths.cache_dir={cache}", f"hydra.run.dir={tmp_path / 'run'}"],
                         capture_output=True, text=True, cwd=tmp_path, timeout=600)
    assert res.returncode == 2 and "Traceback" not in res.stderr, res.stderr[-3000:]
    assert res.stderr.strip().splitlines()[-1].startswith(f"error: ckpt_path={ckpts['two']} was trained on other "
                                                         "data than")
    assert not (tmp_path / "run" / "metrics.json").exists()

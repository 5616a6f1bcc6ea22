"""``record.base_in_mask``: a recording says whether its masks hold the static base, and the self-model trained
on it (``data=recorded``) predicts the base's pixels directly; without it, nothing is taken for static."""

import math

import numpy as np
import pytest
import torch

from hardware.record import main as record_main
from hardware.recording import read_recording
from selfmodel.base.builders import build_datamodule
from selfmodel.model_kinds import model_kind
from selfmodel.run.train import train
from sim import ArmSimulator
from sim.robot import RobotOptions
from tests.helpers import TINY, compose_config
from tests.sim.robots import two_dof_mjcf

RES = 64
ARM = ["arm.ids=[4,9]", "arm.joint_names=[yaw,pitch]", "arm.offsets=[0,0]", "arm.directions=[1,-1]",
       "arm.limits=[[-1.4,1.4],[-1.2,1.2]]", "arm.rest=[0,0]"]


@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    root = tmp_path_factory.mktemp("base")
    robot = two_dof_mjcf(root / "two.xml")
    out = {}
    for base in (True, False):
        path = root / f"base_{base}"
        record_main([f"out={path}", "frames=40", "--sim", "progress=false", f"record.resolution={RES}",
                     f"robot={robot}", f"record.base_in_mask={str(base).lower()}", *ARM])
        out[base] = path
    return robot, out


def _module(tmp_path, path):
    over = [*TINY, "data=recorded", f"data.path={path}", f"data.resolution={RES}"]
    cfg = compose_config(tmp_path / "run", tmp_path / "cache", over)
    dm = build_datamodule(cfg)
    dm.setup()
    return cfg, dm, model_kind(cfg.model.kind).build(cfg, dm)


def test_manifest_says_whether_the_masks_hold_the_base(recordings):
    _, paths = recordings
    for base, path in paths.items():
        rec = read_recording(path)
        assert rec.manifest["base_in_mask"] is base and rec.q.shape == (40, 2)
    dark = read_recording(paths[True]).load_frame(0).mean(axis=-1) < 0.35 * 255
    light = read_recording(paths[False]).load_frame(0).mean(axis=-1) < 0.35 * 255
    assert dark.sum() > light.sum() + 40  # the base is drawn dark only when it belongs to the mask


def test_self_model_predicts_the_static_base_pixels_of_a_base_in_mask_recording(recordings, tmp_path, capsys):
    robot, paths = recordings
    cfg, dm, module = _module(tmp_path, paths[True])
    assert dm.static_in_mask and dm.n_joints == 2 and module.field.n_joints == 2
    module.prepare_from_data(dm)
    assert "static parts:" in capsys.readouterr().out
    static = module.field.static.pixels.reshape(RES, RES).numpy()
    # known answer: the base as the simulator draws it (the same camera), robot in every frame
    sim = ArmSimulator(resolution=RES, robot=RobotOptions(path=str(robot), mask_base=True,
                                                          joint_limits=((-1.4, 1.4), (-1.2, 1.2))))
    base = sim.render(np.zeros(2)).base_mask
    assert base.sum() > 30
    assert static[base].mean() > 0.95  # the base's pixels are static
    assert static.sum() < base.sum() * 1.6  # and little else (a shoulder covering its top in every pose)
    q = torch.from_numpy(read_recording(paths[True]).q[:3])
    pred = module.render_images(q, coarse_to_fine=False)[:, 0]
    assert torch.all(pred[:, torch.from_numpy(static)] == 1.0)  # predicted directly, whatever the field says


def test_without_base_in_mask_nothing_is_static(recordings, tmp_path, capsys):
    _, paths = recordings
    _, dm, module = _module(tmp_path, paths[False])
    assert not dm.static_in_mask
    module.prepare_from_data(dm)
    assert not module.field.static.known and "static parts:" not in capsys.readouterr().out


def test_train_on_a_two_servo_base_in_mask_recording(recordings, tmp_path, capsys):
    _, paths = recordings
    cfg = compose_config(tmp_path / "run", tmp_path / "cache", [*TINY, "data=recorded", f"data.path={paths[True]}"])
    metrics = train(cfg)
    assert math.isfinite(metrics["test/mask_mse"]) and metrics["train/steps"] == 6
    assert "static parts:" in capsys.readouterr().out

"""The damage task (``python -m selfmodel.tasks task=damage``) on arms with 2 and 6 joints from robot files: it
runs, detects and scores, and the damaged arm is the same robot file with one link altered."""

import json
import math

import pytest

from selfmodel.data.sim import SimDataModule
from selfmodel.pipeline import MaskPipeline
from selfmodel.run.train import train
from selfmodel.tasks.command import main
from selfmodel.tasks.damage import detect_damage
from tests.helpers import TINY, compose_config
from tests.sim.robots import six_dof_mjcf, two_dof_mjcf
from tests.tasks.oracle import SimulatorSelfModel

ARGS = ["detect.n_calibration=6", "detect.n_intact=4", "detect.n_damaged=4", "detect.window=2",
        "recover.frames=[2,4]", "recover.max_steps=2", "recover.batch_size=2", "n_test=4"]


@pytest.mark.parametrize(("robot", "n", "variant"), [("two", 2, "short_link"), ("six", 6, "bent_link")])
def test_damage_task_runs_and_scores_on_n_joint_arms(tmp_path, robot, n, variant):
    path = (two_dof_mjcf if robot == "two" else six_dof_mjcf)(tmp_path / f"{robot}.xml")
    run = tmp_path / "run"
    train(compose_config(run, tmp_path / "cache", [*TINY, f"data.robot={path}"]))
    ckpt = run / "checkpoints" / "last.ckpt"
    out = tmp_path / "task"
    assert main(["task=damage", f"ckpt_path={ckpt}", f"out_dir={out}", f"variant={variant}", *ARGS]) == 0
    metrics = json.loads((out / f"task_damage_{variant}.json").read_text())
    assert metrics["task/damage_variant"] == variant
    for key in ("task/damage_false_alarm_rate", "task/damage_threshold", "task/damage_intact_error",
                "task/damage_mse_before", "task/damage_mse_after_2", "task/damage_mse_after_4",
                "task/damage_recover_s_4", "task/damage_nn_mse_4"):
        assert math.isfinite(metrics[key]) and metrics[key] >= 0.0, key
    assert 0.0 <= metrics["task/damage_false_alarm_rate"] <= 1.0
    assert (out / f"task_damage_{variant}.png").stat().st_size > 0


@pytest.mark.parametrize(("robot", "n"), [("two", 2), ("six", 6)])
@pytest.mark.parametrize("variant", ["short_link", "bent_link", "no_end_effector"])
def test_a_perfect_intact_model_detects_each_damage_of_an_n_joint_arm(tmp_path, robot, n, variant):
    """Known answer: the intact arm's own renders never false-alarm, and every damaged variant of the same file
    is told apart within a few frames."""
    path = (two_dof_mjcf if robot == "two" else six_dof_mjcf)(tmp_path / f"{robot}.xml")
    kw = dict(robot=str(path), resolution=64, seed=3, cache_dir=str(tmp_path / "cache"), batch_size=8,
              eval_batch_size=8, progress=False)
    intact = SimDataModule(variant="intact", n_train=4, n_val=12, n_test=8, **kw)
    damaged = SimDataModule(variant=variant, n_train=4, n_val=8, n_test=4, **kw)
    intact.setup()
    damaged.setup()
    assert intact.n_joints == damaged.n_joints == n
    oracle = SimulatorSelfModel(intact.simulator, MaskPipeline())
    out = detect_damage(oracle, intact.loader("val"), intact.loader("test"), damaged.loader("val"), k=3.0,
                        window=2, metric="iou")
    assert float(out["calibration_errors"].max()) == 0.0 and out["false_alarm_rate"] == 0.0
    assert out["detected"] and out["delay_frames"] <= 3
    assert float(out["damaged_errors"].mean()) > 0.0

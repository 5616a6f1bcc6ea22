"""Tasks run by train.py after scoring (tasks.run), limited to grid cells by tasks.corruptions."""

import json

import pytest
from omegaconf import OmegaConf

from selfmodel.run.train import train
from selfmodel.tasks.settings import tasks_for_run
from tests.helpers import TINY, compose_config


def test_tasks_run_only_in_the_listed_cells():
    cfg = OmegaConf.create({"tasks": {"run": ["trajectory", "damage"], "corruptions": ["sp_10"]},
                            "corruption_name": "sp_10"})
    assert tasks_for_run(cfg) == ["trajectory", "damage"]
    cfg.corruption_name = "clean"
    assert tasks_for_run(cfg) == []
    cfg.tasks.corruptions = None
    assert tasks_for_run(cfg) == ["trajectory", "damage"]
    assert tasks_for_run(OmegaConf.create({"tasks": {"run": []}})) == []
    with pytest.raises(ValueError, match=r"unknown task\(s\) \['walk'\]; allowed: trajectory, damage"):
        tasks_for_run(OmegaConf.create({"tasks": {"run": ["walk"]}}))


def test_train_runs_the_configured_tasks_into_metrics_json(tmp_path):
    cfg = compose_config(tmp_path, tmp_path / "cache", [
        *TINY, "corruption=sp_10", "tasks.run=[trajectory,damage]", "tasks.corruptions=[sp_10]",
        "+tasks.trajectory.spiral.n_waypoints=2", "+tasks.trajectory.steps=2", "+tasks.trajectory.first_steps=2",
        "+tasks.trajectory.restarts=1", "+tasks.trajectory.floor_restarts=1", "+tasks.trajectory.estimate.spacing=0.03",
        "+tasks.trajectory.estimate.resolution=16", "+tasks.trajectory.estimate.relinearize=1",
        "+tasks.damage.detect.n_calibration=4", "+tasks.damage.detect.n_intact=2", "+tasks.damage.detect.n_damaged=2",
        "+tasks.damage.detect.window=1", "+tasks.damage.recover.frames=[2]", "+tasks.damage.recover.max_steps=1",
        "+tasks.damage.recover.batch_size=2", "+tasks.damage.n_test=2",
    ])
    metrics = train(cfg)
    on_disk = json.loads((tmp_path / "metrics.json").read_text())
    assert on_disk["task/trajectory_n_waypoints"] == 2
    assert on_disk["task/damage_variant"] == "short_link"
    assert on_disk["task/damage_mse_after_2"] >= 0.0
    assert metrics["task/trajectory_error_m"] == on_disk["task/trajectory_error_m"]
    assert (tmp_path / "task_trajectory.json").is_file() and (tmp_path / "task_damage_short_link.png").is_file()


def test_bare_names_are_lists_and_a_cell_filter_needs_a_cell():
    cfg = OmegaConf.create({"tasks": {"run": "trajectory", "corruptions": "sp_10"}, "corruption_name": "sp_10"})
    assert tasks_for_run(cfg) == ["trajectory"]
    no_cell = OmegaConf.create({"tasks": {"run": ["damage"], "corruptions": ["sp_10"]}})
    with pytest.raises(ValueError, match="tasks.corruptions selects grid cells .* use corruption=NAME"):
        tasks_for_run(no_cell)


def test_bad_task_settings_fail_before_training(tmp_path):
    cfg = compose_config(tmp_path, tmp_path / "cache", [*TINY, "tasks.run=[trajectory]", "+tasks.trajectory.speed=3"])
    with pytest.raises(ValueError, match="bad override for task trajectory"):
        train(cfg)
    assert not (tmp_path / "checkpoints").exists()  # nothing was trained


def test_an_unreachable_task_target_is_refused_before_training(tmp_path):
    # issue 14: found before the training budget is spent, not after (it was a task error in metrics.json)
    cfg = compose_config(tmp_path, tmp_path / "cache", [
        *TINY, "tasks.run=[trajectory]", "+tasks.trajectory.spiral.centre=[0,0,0.4]",
        "+tasks.trajectory.spiral.n_waypoints=2"])
    with pytest.raises(ValueError, match=r"^tasks.trajectory.spiral: .* the arm reaches at most"):
        train(cfg)
    assert not (tmp_path / "metrics.json").exists() and not (tmp_path / "config_resolved.yaml").exists()

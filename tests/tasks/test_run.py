import json

import pytest

from selfmodel import runner
from selfmodel.tasks.command import main
from selfmodel.tasks.settings import task_config
from tests.helpers import TINY, compose_config


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    cfg = compose_config(out, tmp_path_factory.mktemp("cache"), TINY)
    runner.train(cfg)
    return out / "checkpoints" / "last.ckpt"


def test_trajectory_command_writes_its_keys_and_figure(checkpoint, tmp_path):
    rc = main(["trajectory", f"ckpt_path={checkpoint}", f"out_dir={tmp_path}", "spiral.n_waypoints=3",
               "steps=3", "first_steps=3", "restarts=2", "estimate.spacing=0.03"])
    assert rc == 0
    metrics = json.loads((tmp_path / "task_trajectory.json").read_text())
    for key in ("task/trajectory_error_m", "task/trajectory_error_max_m", "task/trajectory_floor_m"):
        assert metrics[key] >= 0.0
    assert metrics["task/trajectory_error_max_m"] >= metrics["task/trajectory_error_m"]
    assert metrics["task/trajectory_floor_m"] < 1e-3  # the spiral is reachable
    assert (tmp_path / "task_trajectory.png").stat().st_size > 0


def test_damage_command_writes_its_keys_and_figure(checkpoint, tmp_path):
    rc = main(["damage", f"ckpt_path={checkpoint}", f"out_dir={tmp_path}", "variant=bent_link",
               "detect.n_calibration=6", "detect.n_intact=4", "detect.n_damaged=4", "detect.window=2",
               "recover.frames=[2,4]", "recover.max_steps=2", "recover.batch_size=2", "n_test=4"])
    assert rc == 0
    metrics = json.loads((tmp_path / "task_damage_bent_link.json").read_text())
    assert metrics["task/damage_variant"] == "bent_link"
    for key in ("task/damage_false_alarm_rate", "task/damage_mse_before", "task/damage_mse_after_2",
                "task/damage_mse_after_4", "task/damage_recover_s_4", "task/damage_nn_mse_4"):
        assert metrics[key] >= 0.0
    assert "task/damage_detect_delay_frames" in metrics
    assert (tmp_path / "task_damage_bent_link.png").stat().st_size > 0


def test_bad_arguments_fail_with_one_line(checkpoint, tmp_path, capsys):
    assert main(["walk"]) == 2
    assert "usage: python -m selfmodel.tasks" in capsys.readouterr().err
    assert main(["trajectory"]) == 2
    assert "needs ckpt_path=PATH" in capsys.readouterr().err
    assert main(["trajectory", f"ckpt_path={tmp_path / 'none.ckpt'}"]) == 2
    assert "checkpoint not found" in capsys.readouterr().err
    assert main(["trajectory", f"ckpt_path={checkpoint}", "spiral.centre=[0,0,0.4]", "spiral.n_waypoints=2",
                 f"out_dir={tmp_path}"]) == 2
    err = capsys.readouterr().err
    assert "the arm reaches at most" in err and len(err.strip().splitlines()) == 1
    with pytest.raises(ValueError, match="bad override for task damage"):
        task_config("damage", ["recover.speed=3"])

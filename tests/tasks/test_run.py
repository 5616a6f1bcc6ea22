import json
import subprocess
import sys
from pathlib import Path

import pytest

from selfmodel.run.train import train
from selfmodel.tasks.command import main
from selfmodel.tasks.settings import task_config
from tests.helpers import TINY, compose_config

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    cfg = compose_config(out, tmp_path_factory.mktemp("cache"), TINY)
    train(cfg)
    return out / "checkpoints" / "last.ckpt"


def test_trajectory_command_writes_its_keys_and_figure(checkpoint, tmp_path):
    rc = main(["task=trajectory", f"ckpt_path={checkpoint}", f"out_dir={tmp_path}", "spiral.n_waypoints=3",
               "steps=3", "first_steps=3", "restarts=2", "estimate.spacing=0.03",
               "estimate.resolution=16", "estimate.relinearize=1"])
    assert rc == 0
    metrics = json.loads((tmp_path / "task_trajectory.json").read_text())
    for key in ("task/trajectory_error_m", "task/trajectory_error_max_m", "task/trajectory_floor_m"):
        assert metrics[key] >= 0.0
    assert metrics["task/trajectory_error_max_m"] >= metrics["task/trajectory_error_m"]
    assert metrics["task/trajectory_floor_m"] < 1e-3  # the spiral is reachable
    assert (tmp_path / "task_trajectory.png").stat().st_size > 0


def test_damage_command_writes_its_keys_and_figure(checkpoint, tmp_path):
    rc = main(["task=damage", f"ckpt_path={checkpoint}", f"out_dir={tmp_path}", "variant=bent_link",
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


def _one_line(capsys) -> str:
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1, err
    return err


def test_bad_arguments_fail_with_one_line(checkpoint, tmp_path, capsys):
    assert main(["task=walk"]) == 2
    assert "Could not find 'task/walk'; allowed: damage, trajectory" in _one_line(capsys)
    assert main(["walk"]) == 2
    assert "cannot read the override 'walk'" in _one_line(capsys)
    assert main([]) == 2
    assert "task trajectory needs ckpt_path=PATH" in _one_line(capsys)
    assert main(["task=trajectory", f"ckpt_path={tmp_path / 'none.ckpt'}"]) == 2
    assert "checkpoint not found" in _one_line(capsys)
    assert main(["task=damage", f"ckpt_path={checkpoint}", "recover.speed=3"]) == 2
    assert "Could not override 'recover.speed'. Key 'speed' is not in struct" in _one_line(capsys)
    assert main(["task=trajectory", f"ckpt_path={checkpoint}", "spiral.centre=[0,0,0.4]", "spiral.n_waypoints=2",
                 f"out_dir={tmp_path}"]) == 2
    assert "the arm reaches at most" in _one_line(capsys)
    with pytest.raises(ValueError, match="bad override for task damage"):
        task_config("damage", ["recover.speed=3"])


def test_the_command_line_runs_the_same_way(checkpoint, tmp_path):
    proc = subprocess.run([sys.executable, "-m", "selfmodel.tasks", "task=trajectory", "ckpt_path=/nowhere.ckpt"],
                          capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert proc.returncode == 2 and proc.stderr.strip() == "error: checkpoint not found: /nowhere.ckpt"
    proc = subprocess.run([sys.executable, "-m", "selfmodel.tasks", "--help"], capture_output=True, text=True,
                          cwd=ROOT, timeout=300)
    assert proc.returncode == 0 and "task=trajectory|damage ckpt_path=PATH" in proc.stdout

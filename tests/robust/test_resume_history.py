"""Issue 14, reproduction 8: a run killed mid-way and resumed keeps its whole CSV history and reports its total
fit time; Lightning's mid-epoch loader warning becomes one explaining line."""

import csv

import pytest

from selfmodel.run.train import train
from selfmodel.training import checkpoint_writing
from selfmodel.training.history import MID_EPOCH_NOTE
from tests.helpers import TINY, compose_config

RealCheckpoint = checkpoint_writing.StepCheckpoint


class KilledError(RuntimeError):
    pass


class CheckpointThenKill(RealCheckpoint):
    """A checkpoint every 2 steps, and a 'kill' as the step after the checkpoint of step 4 starts."""

    def __init__(self, **kwargs) -> None:
        kwargs["every_n_train_steps"] = 2
        super().__init__(**kwargs)

    def on_train_batch_start(self, trainer, *args, **kwargs) -> None:
        super().on_train_batch_start(trainer, *args, **kwargs)  # the checkpoint of the step before
        if trainer.global_step == 4:
            raise KilledError("killed after the checkpoint of step 4")


def _steps(folder) -> list[str]:
    with open(folder / "csv" / "metrics.csv", newline="") as f:
        return [row["step"] for row in csv.DictReader(f) if row.get("train/loss")]


def test_a_killed_and_resumed_run_keeps_its_whole_history_and_total_time(tmp_path, monkeypatch, capsys):
    cache = tmp_path / "cache"
    whole = train(compose_config(tmp_path / "whole", cache, TINY))
    with monkeypatch.context() as m:
        m.setattr(checkpoint_writing, "StepCheckpoint", CheckpointThenKill)
        with pytest.raises(KilledError):
            train(compose_config(tmp_path / "killed", cache, TINY))
    assert not (tmp_path / "killed" / "metrics.json").exists()
    before = _steps(tmp_path / "killed")
    capsys.readouterr()
    resumed = train(compose_config(tmp_path / "killed", cache, TINY))
    assert MID_EPOCH_NOTE in capsys.readouterr().out  # 4 steps of 5 per epoch: resumed mid-epoch
    after = _steps(tmp_path / "killed")
    assert after[: len(before)] == before and len(before) >= 4
    assert after == _steps(tmp_path / "whole")  # every step once, as in the run that was never killed
    assert resumed["train/steps"] == whole["train/steps"] == 6
    assert resumed["time/fit_s"] > 0

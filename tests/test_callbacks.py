"""The ``callbacks`` config group: what a training run's Trainer gets."""

import pytest
from lightning.pytorch.callbacks import LearningRateMonitor, ModelCheckpoint

from selfmodel.training.callbacks import build_callbacks
from selfmodel.training.checkpoint_writing import StepCheckpoint
from selfmodel.training.progress import BudgetProgressBar
from tests.helpers import compose_config


def test_default_callbacks_in_order_with_the_checkpoints_in_the_run_folder(tmp_path):
    cfg = compose_config(tmp_path, tmp_path / "cache")
    callbacks = build_callbacks(cfg.callbacks, with_logger=True, progress_bar=True)
    assert [type(c) for c in callbacks] == [StepCheckpoint, LearningRateMonitor, BudgetProgressBar]
    assert callbacks[0].dirpath == str(tmp_path / "checkpoints")
    assert callbacks[0].save_last and callbacks[0].save_top_k == 0


def test_lr_monitor_needs_a_logger_and_the_bar_a_terminal(tmp_path):
    cfg = compose_config(tmp_path, tmp_path / "cache")
    callbacks = build_callbacks(cfg.callbacks, with_logger=False, progress_bar=False)
    assert [type(c) for c in callbacks] == [StepCheckpoint]


def test_callbacks_none_and_an_added_one(tmp_path):
    cfg = compose_config(tmp_path, tmp_path / "cache", ["callbacks=none"])
    assert build_callbacks(cfg.get("callbacks"), with_logger=True, progress_bar=True) == []
    cfg = compose_config(tmp_path, tmp_path / "cache", [
        "~callbacks.lr_monitor", "+callbacks.stop={_target_: lightning.pytorch.callbacks.EarlyStopping, "
        "monitor: val/mask_mse}",
    ])
    names = [type(c).__name__ for c in build_callbacks(cfg.callbacks, with_logger=True, progress_bar=True)]
    assert names == ["StepCheckpoint", "BudgetProgressBar", "EarlyStopping"]


def test_a_plain_model_checkpoint_becomes_a_step_checkpoint(tmp_path):
    cfg = compose_config(tmp_path, tmp_path / "cache", ["callbacks.model_checkpoint._target_="
                                                        "lightning.pytorch.callbacks.ModelCheckpoint"])
    (ckpt, *_) = build_callbacks(cfg.callbacks, with_logger=True, progress_bar=True)
    assert type(ckpt) is StepCheckpoint and isinstance(ckpt, ModelCheckpoint) and ckpt.save_last


def test_a_bad_refresh_rate_is_refused():
    with pytest.raises(ValueError, match="callbacks.progress_bar.refresh_rate must be >= 1"):
        BudgetProgressBar(refresh_rate=0)

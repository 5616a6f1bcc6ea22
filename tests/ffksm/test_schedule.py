"""The shared optimiser / budget schedule (selfmodel.training.schedule) and both LightningModules using it."""

from datetime import timedelta
from types import SimpleNamespace

import lightning as L
import pytest
import torch
from lightning.pytorch.callbacks import Callback, Timer

from selfmodel.ffksm.module import FFKSMModule
from selfmodel.segment.module import SegmenterModule
from selfmodel.training.schedule import adam_with_budget_decay, budget_progress, budget_timer


def _timer(seconds: float | None, elapsed: float) -> Timer:
    timer = Timer(duration=None if seconds is None else timedelta(seconds=seconds))
    timer.time_elapsed = lambda stage="train": elapsed  # as if ``elapsed`` s of training had run
    return timer


# A callback merely named Timer (with a ``_duration``, what the modules read before) is not Lightning's timer.
NamedTimer = type("Timer", (Callback,), {"_duration": 1.0, "time_elapsed": lambda self, stage="train": 1.0})


def test_progress_is_steps_or_time_whichever_is_further():
    trainer = SimpleNamespace(callbacks=[NamedTimer(), _timer(None, 50.0), _timer(200.0, 50.0)])
    assert budget_timer(trainer) is trainer.callbacks[2]
    assert budget_progress(trainer, 10, 100) == pytest.approx(0.25)  # time: 50 of 200 s
    assert budget_progress(trainer, 80, 100) == pytest.approx(0.8)  # steps
    assert budget_progress(trainer, 80, None) == pytest.approx(0.25)
    assert budget_progress(SimpleNamespace(callbacks=[_timer(10.0, 50.0)]), 0, None) == 1.0  # clamped
    assert budget_progress(None, 3, 4) == 0.75
    assert budget_progress(None, 3, None) == 0.0
    assert budget_progress(SimpleNamespace(callbacks=[NamedTimer(), _timer(None, 5.0)]), 1, 4) == 0.25


def test_a_trainer_with_max_time_has_its_timer_found_by_type():
    trainer = L.Trainer(max_time={"seconds": 120}, logger=False, enable_progress_bar=False,
                        enable_model_summary=False, enable_checkpointing=False)
    timer = budget_timer(trainer)
    assert isinstance(timer, Timer) and timer.time_remaining() == pytest.approx(120.0)
    assert budget_timer(L.Trainer(max_steps=5, logger=False, enable_checkpointing=False)) is None


@pytest.mark.parametrize("kind", ["ffksm", "segmenter"])
def test_both_modules_decay_over_the_time_budget(kind):
    if kind == "ffksm":
        module = FFKSMModule(field=dict(width=8, num_frequencies=2), renderer=dict(num_samples=4), lr=1e-2,
                             lr_final=1e-4, decay_steps=1000)
    else:
        module = SegmenterModule(width=2, depth=1, lr=1e-2, lr_final=1e-4, decay_steps=1000)
    module._trainer = SimpleNamespace(callbacks=[_timer(60.0, 30.0)], max_steps=-1)
    assert module.training_progress(100) == pytest.approx(0.5)
    conf = module.configure_optimizers()
    assert conf["lr_scheduler"]["interval"] == "step"
    conf["optimizer"].step()
    conf["lr_scheduler"]["scheduler"].step()
    assert conf["optimizer"].param_groups[0]["lr"] == pytest.approx(1e-2 * 0.01**0.5)


def test_adam_with_budget_decay_ends_at_lr_final_and_refuses_zero():
    p = [torch.nn.Parameter(torch.zeros(2))]
    conf = adam_with_budget_decay(p, 1e-2, 1e-4, lambda step: min(1.0, step / 4), weight_decay=0.1)
    assert conf["optimizer"].param_groups[0]["weight_decay"] == 0.1
    for _ in range(6):
        conf["optimizer"].step()
        conf["lr_scheduler"]["scheduler"].step()
    assert conf["optimizer"].param_groups[0]["lr"] == pytest.approx(1e-4)
    with pytest.raises(ValueError, match="model.lr"):
        adam_with_budget_decay(p, 0.0, 1e-4, lambda step: 0.0)

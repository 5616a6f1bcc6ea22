import lightning as L
import pytest
import torch

from selfmodel.data.sim import SimDataModule
from selfmodel.ffksm.module import FFKSMModule
from selfmodel.pipeline import MaskPipeline
from selfmodel.tasks.damage import (
    calibrate_threshold,
    detect_damage,
    detect_stream,
    fine_tune,
    ground_truth_errors,
    recover,
    window_means,
)
from sim.camera_file import camera_to_mapping
from tests.tasks.oracle import SimulatorSelfModel


@pytest.fixture(scope="module")
def datamodules(tmp_path_factory):
    cache = str(tmp_path_factory.mktemp("renders"))
    kw = dict(resolution=32, seed=5, cache_dir=cache, batch_size=8, eval_batch_size=16, progress=False)
    intact = SimDataModule(variant="intact", n_train=64, n_val=16, n_test=12, **kw)
    damaged = SimDataModule(variant="short_link", n_train=40, n_val=12, n_test=16, **kw)
    intact.setup()
    damaged.setup()
    return intact, damaged


def test_threshold_and_stream_decisions_on_known_errors():
    cal = torch.tensor([1.0, 3.0] * 5)
    assert window_means(cal, 2).tolist() == [2.0] * 9
    assert calibrate_threshold(cal, k=3.0, window=2) == pytest.approx(2.0)  # the window means never vary
    assert calibrate_threshold(cal, k=1.0, window=1) == pytest.approx(2.0 + float(cal.std()))
    intact = torch.tensor([1.0, 1.0, 1.0, 7.0, 1.0, 1.0])  # a spike: two intact windows go over
    damaged = torch.tensor([1.0, 2.0, 6.0, 6.0])
    out = detect_stream(intact, damaged, threshold=3.5, window=2)
    assert out["false_alarm_rate"] == pytest.approx(2 / 5)  # windows (1, 7) and (7, 1) of five
    assert out["delay_frames"] == 3  # the window ending on the third damaged frame: (2 + 6) / 2 = 4
    none = detect_stream(intact, torch.ones(4), threshold=10.0, window=2)
    assert none["delay_frames"] is None and not none["detected"]
    with pytest.raises(ValueError, match="window must be an int >= 1"):
        window_means(cal, 0)


def test_a_perfect_intact_model_detects_a_short_link_and_never_false_alarms(datamodules):
    intact, damaged = datamodules
    oracle = SimulatorSelfModel(intact.simulator, MaskPipeline())
    out = detect_damage(oracle, intact.loader("val"), intact.loader("test"), damaged.loader("val"), k=3.0,
                        window=2)
    assert float(out["calibration_errors"].max()) == 0.0  # it is the intact arm exactly
    assert out["false_alarm_rate"] == 0.0
    assert out["detected"] and out["delay_frames"] <= 2
    assert float(out["damaged_errors"].mean()) > 0.002
    by_iou = detect_damage(oracle, intact.loader("val"), intact.loader("test"), damaged.loader("val"), window=2,
                           metric="iou")
    assert by_iou["false_alarm_rate"] == 0.0 and by_iou["detected"]


def _fit(dm, steps: int) -> FFKSMModule:
    module = FFKSMModule(camera=camera_to_mapping(dm.camera),
                         field=dict(width=16, num_frequencies=4), renderer=dict(num_samples=8,
                         workspace_radius=dm.workspace_radius), rays_per_image=64, warmup_steps=10,
                         decay_steps=steps, seed=0)
    trainer = L.Trainer(accelerator="cpu", max_steps=steps, logger=False, enable_checkpointing=False,
                        enable_progress_bar=False, enable_model_summary=False, limit_val_batches=0)
    trainer.fit(module, train_dataloaders=dm.train_dataloader())
    return module.eval()


def test_fine_tuning_on_damaged_frames_lowers_the_damaged_error(datamodules):
    torch.manual_seed(0)
    intact, damaged = datamodules
    model = _fit(intact, 40)
    before = ground_truth_errors(model, damaged.loader("test"))
    weights = {k: v.clone() for k, v in model.state_dict().items()}
    tuned, seconds = fine_tune(model, damaged.dataset("train"), 32, max_steps=40, batch_size=8, lr=3e-3)
    after = ground_truth_errors(tuned, damaged.loader("test"))
    assert seconds > 0
    assert float(after.mean()) < float(before.mean())
    # The original is untouched: fine-tuning works on a copy.
    assert all(torch.equal(weights[k], v) for k, v in model.state_dict().items())
    curve = recover(model, damaged.dataset("train"), damaged.loader("test"), frames=(8,), max_steps=2,
                    batch_size=8)
    assert curve["mse_before"] == pytest.approx(float(before.mean()), rel=1e-5)
    assert set(curve["mse_after"]) == {8} and curve["nn_mse"][8] > 0
    with pytest.raises(ValueError, match="exceeds the 40 damaged frames"):
        fine_tune(model, damaged.dataset("train"), 41)

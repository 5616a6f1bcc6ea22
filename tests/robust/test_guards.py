"""Issue 14, reproductions 1 and 4 and the class: a non-finite loss, parameter or stage output stops the run in
one line naming where it appeared; no metrics.json; the last finite checkpoint is kept."""

import json
import pickle

import lightning as L
import numpy as np
import pytest
import torch
from torch import nn
from torch.utils.data import DataLoader, TensorDataset

from selfmodel.base.finite import NonFiniteError, check_finite, check_finite_state, guard_stage
from selfmodel.data.cache import RenderSet
from selfmodel.data.dataset import CompositedDataset
from selfmodel.pipeline import MaskPipeline
from selfmodel.run.evaluate import evaluate
from selfmodel.run.train import train
from selfmodel.training.callbacks import FiniteGuard
from tests.helpers import TINY, compose_config


class NaNAfter(nn.Module):
    """Identity that starts returning NaN at its ``n``-th call."""

    def __init__(self, n: int = 0) -> None:
        super().__init__()
        self.n, self.calls = n, 0

    def forward(self, x, reference=None):
        self.calls += 1
        return x * float("nan") if self.calls > self.n else x


def test_check_finite_names_the_stage_and_counts():
    assert check_finite("corruption", torch.ones(2, 3)).shape == (2, 3)
    x = torch.zeros(1, 1, 2, 2)
    x[0, 0, 0, 0] = float("inf")
    x[0, 0, 1, 1] = float("nan")
    with pytest.raises(NonFiniteError, match=r"^the segmenter stage produced non-finite values \(1 NaN and 1 "
                                             r"infinite of 4 values\)$"):
        check_finite("segmenter", (torch.ones(1), {"mask": x}))


def test_a_guarded_stage_raises_at_its_first_nan_and_stays_picklable():
    den = guard_stage(guard_stage(NaNAfter(1), "denoiser"), "denoiser")
    assert len(den._forward_hooks) == 1
    den(torch.ones(1, 3, 4, 4))
    with pytest.raises(NonFiniteError, match=r"^the denoiser \(NaNAfter\) stage produced non-finite"):
        den(torch.ones(1, 3, 4, 4))
    assert isinstance(pickle.loads(pickle.dumps(den)), NaNAfter)  # data-loader workers pickle modules


def test_the_mask_pipeline_names_the_stage_that_made_the_nan():
    image = torch.rand(2, 3, 8, 8)
    with pytest.raises(NonFiniteError, match=r"^the denoiser \(NaNAfter\) stage"):
        MaskPipeline(denoiser=NaNAfter())(image)
    with pytest.raises(NonFiniteError, match=r"^the segmenter \(NaNAfter\) stage"):
        MaskPipeline(segmenter=NaNAfter())(image)


def test_a_corruption_that_makes_nan_raises_naming_the_corruption():
    n, res = 2, 8
    renders = RenderSet(q=np.zeros((n, 4), np.float32), rgb=np.full((n, res, res, 3), 255, np.uint8),
                        robot_mask=np.zeros((n, res, res), bool), geometry_mask=np.zeros((n, res, res), bool),
                        ee=np.zeros((n, 3), np.float32))

    class BadNoise(nn.Module):
        kind = "gauss"

        def forward(self, x, generator=None):
            return x / torch.zeros_like(x) - x / torch.zeros_like(x)  # inf - inf: NaN, another way

    ds = CompositedDataset(renders, "test", 0, noise=BadNoise())
    with pytest.raises(NonFiniteError, match=r"^the corruption stage produced non-finite values"):
        ds[0]


class Tiny(L.LightningModule):
    """y = w x, trained on data whose ``bad_step``-th batch holds an infinity (another way to a NaN loss)."""

    def __init__(self, lr: float = 0.01) -> None:
        super().__init__()
        self.save_hyperparameters()
        self.w = nn.Parameter(torch.ones(1))

    def training_step(self, batch, batch_idx):
        (x,) = batch
        return ((self.w * x - 1.0) ** 2).mean()

    def configure_optimizers(self):
        return torch.optim.SGD(self.parameters(), lr=self.hparams.lr)


def _fit(tmp_path, data: torch.Tensor, lr: float, steps: int = 8):
    ckpt = L.pytorch.callbacks.ModelCheckpoint(dirpath=tmp_path, save_last=True, save_top_k=0,
                                               every_n_train_steps=1)
    trainer = L.Trainer(max_steps=steps, callbacks=[FiniteGuard(), ckpt], logger=False, enable_progress_bar=False,
                        enable_model_summary=False, accelerator="cpu")
    trainer.fit(Tiny(lr), DataLoader(TensorDataset(data), batch_size=1))


def test_the_guard_stops_at_the_first_non_finite_loss_and_keeps_the_last_finite_checkpoint(tmp_path):
    data = torch.ones(8, 1)
    data[3] = float("inf")  # the 4th batch: step 3
    with pytest.raises(NonFiniteError, match=r"^training stopped at step 3: the loss is (inf|nan) \(not finite\)"):
        _fit(tmp_path, data, lr=0.01)
    saved = torch.load(tmp_path / "last.ckpt", weights_only=False)
    assert saved["global_step"] == 3 and torch.isfinite(saved["state_dict"]["w"]).all()


def test_the_guard_stops_at_a_parameter_that_overflowed_from_a_finite_loss(tmp_path):
    data = torch.full((8, 1), 1e19)  # loss ~1e38 is finite; its gradient times lr overflows w to inf
    with pytest.raises(NonFiniteError, match=r"^training stopped at step 1: parameter w is not finite .*learning "
                                             r"rate 1e\+10 is far too high"):
        _fit(tmp_path, data, lr=1e10)
    assert not (tmp_path / "last.ckpt").exists() or torch.isfinite(
        torch.load(tmp_path / "last.ckpt", weights_only=False)["state_dict"]["w"]).all()


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    out, cache = tmp_path_factory.mktemp("run"), tmp_path_factory.mktemp("cache")
    train(compose_config(out, cache, TINY))
    return out, cache


def test_nan_training_stops_with_one_line_and_writes_no_metrics(finished, tmp_path):
    _, cache = finished
    cfg = compose_config(tmp_path, cache, TINY + ["trainer.max_steps=30", "model.module.lr=1e30",
                                                  "model.module.lr_final=1e30"])
    with pytest.raises(NonFiniteError, match=r"^training stopped at step \d+: .*model.module.lr"):
        train(cfg)
    assert not (tmp_path / "metrics.json").exists()
    assert not list(tmp_path.glob("checkpoints/*.ckpt"))  # no NaN checkpoint, none finite was due


def test_a_checkpoint_with_nan_weights_is_refused_by_evaluate(finished, tmp_path):
    out, cache = finished
    ckpt = torch.load(out / "checkpoints" / "last.ckpt", weights_only=False)
    key = next(k for k in ckpt["state_dict"] if k.startswith("field."))
    ckpt["state_dict"][key] = ckpt["state_dict"][key] * float("nan")
    torch.save(ckpt, tmp_path / "nan.ckpt")
    cfg = compose_config(tmp_path / "eval", cache, TINY + [f"ckpt_path={tmp_path / 'nan.ckpt'}"])
    with pytest.raises(NonFiniteError, match=r"holds non-finite weights \(1 of \d+ tensors"):
        evaluate(cfg)
    assert not (tmp_path / "eval" / "metrics.json").exists()
    with pytest.raises(NonFiniteError):
        check_finite_state({"a": torch.tensor([1.0, float("inf")])}, "x")


def test_a_denoiser_making_nan_stops_evaluate_and_train_naming_the_denoiser(finished, tmp_path):
    _, cache = finished
    bad = ["noise=gauss", "denoise=nlm", "denoise.sigma=1e38"]
    cfg = compose_config(tmp_path / "den", cache, ["model=denoise", "data.resolution=32", "data.n_train=40",
                                                   "data.n_val=8", "data.n_test=8", "data.progress=false", *bad])
    with pytest.raises(NonFiniteError, match=r"^the denoiser \(NLM\) stage produced non-finite values"):
        evaluate(cfg)
    assert not (tmp_path / "den" / "metrics.json").exists()
    with pytest.raises(NonFiniteError, match=r"^the denoiser \(NLM\) stage produced non-finite values"):
        train(compose_config(tmp_path / "ffksm", cache, TINY + bad))
    assert not (tmp_path / "ffksm" / "metrics.json").exists()
    good = json.loads((finished[0] / "metrics.json").read_text())
    assert good["test/train_mask_iou"] == 1.0  # the valid run is untouched by all this

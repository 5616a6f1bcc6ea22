"""A tiny segmenter overfits a few images; checkpoints round-trip through LearnedSegmenter; scoring works."""

from __future__ import annotations

import lightning as L
import pytest
import torch
from torch.utils.data import DataLoader, Dataset

from selfmodel.background.composited import ProceduralBackground, composite
from selfmodel.metrics.mask import mask_iou
from selfmodel.segment.color import ColorThresholdSegmenter
from selfmodel.segment.evaluate import score_segmenters, table_rows, write_table
from selfmodel.segment.learned import LearnedSegmenter
from selfmodel.segment.module import SegmenterModule, segmentation_loss
from selfmodel.segment.visualize import colorize_mask, save_segmentation_grid
from tests.segment.synthetic import synthetic_arm


class _Frames(Dataset):
    def __init__(self, n: int, size: int = 32, clutter: bool = True, reference: bool = False) -> None:
        g = torch.Generator().manual_seed(1)
        bg = torch.stack([ProceduralBackground("dark").sample(g, size, size) for _ in range(n)])
        image, self.mask, geom = synthetic_arm(n, size)
        self.image = composite(image, geom, bg) if clutter else image
        other, _, geom2 = synthetic_arm(n, size, seed=9)
        self.reference = composite(other, geom2, bg) if reference else None

    def __len__(self) -> int:
        return len(self.mask)

    def __getitem__(self, i: int) -> dict:
        item = {"image": self.image[i], "mask": self.mask[i], "index": i}
        if self.reference is not None:
            item["reference"] = self.reference[i]
        return item


@pytest.fixture(autouse=True)
def _one_thread():
    # tiny convolutions: one thread avoids OpenMP spin-waiting on a busy 2-core machine (6x faster here)
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def _fit(module: SegmenterModule, data: Dataset, steps: int) -> None:
    trainer = L.Trainer(
        accelerator="cpu",
        max_steps=steps,
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
    )
    trainer.fit(module, DataLoader(data, batch_size=len(data)))


def test_loss_is_small_for_confident_correct_logits():
    mask = (torch.rand(2, 1, 8, 8) > 0.8).float()
    good = torch.cat([1 - mask, mask], dim=1) * 20 - 10
    assert float(segmentation_loss(good, mask)) < 1e-3
    assert float(segmentation_loss(-good, mask)) > 5


def test_tiny_segmenter_overfits_cluttered_images_and_beats_color():
    torch.manual_seed(0)
    data = _Frames(4)
    module = SegmenterModule(pe_bands=2, width=8, depth=2, lr=1e-2, lr_final=1e-2)
    _fit(module, data, 120)
    module.eval()
    with torch.no_grad():
        pred = module(data.image)
    iou = float(mask_iou(pred, data.mask))
    assert iou > 0.9
    assert iou > float(mask_iou(ColorThresholdSegmenter()(data.image), data.mask)) + 0.2


def test_checkpoint_round_trip_and_clear_errors(tmp_path):
    data = _Frames(2, reference=True)
    module = SegmenterModule(pe_bands=1, motion_cue=True, width=4, depth=1)
    trainer = L.Trainer(
        accelerator="cpu",
        max_steps=2,
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
    )
    trainer.fit(module, DataLoader(data, batch_size=2))
    path = tmp_path / "seg.ckpt"
    trainer.save_checkpoint(path)
    seg = LearnedSegmenter(path)
    assert seg.uses_reference
    module.eval()
    with torch.no_grad():
        expected = module(data.image, data.reference)
    assert torch.equal(seg(data.image, data.reference), expected)
    with pytest.raises(ValueError, match="pass a reference frame"):
        seg(data.image)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        LearnedSegmenter(tmp_path / "nope.ckpt")
    (tmp_path / "junk.ckpt").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="not a readable checkpoint"):
        LearnedSegmenter(tmp_path / "junk.ckpt")
    ckpt = torch.load(path, weights_only=False)
    ckpt["selfmodel"] = {"kind": "ffksm"}
    torch.save(ckpt, tmp_path / "other.ckpt")
    with pytest.raises(ValueError, match="holds a 'ffksm' model"):
        LearnedSegmenter(tmp_path / "other.ckpt")
    torch.save(
        {"state_dict": {"field.w": torch.zeros(1)}, "hyper_parameters": {"width": 64}},
        tmp_path / "foreign.ckpt",
    )
    with pytest.raises(ValueError, match="not a segmenter checkpoint"):
        LearnedSegmenter(tmp_path / "foreign.ckpt")


def test_score_segmenters_known_answers_and_outputs(tmp_path):
    data = _Frames(6, clutter=False)

    class Oracle(torch.nn.Module):
        def forward(self, image, reference=None):
            return (image.amax(dim=1, keepdim=True) < 0.5).float()

    class Nothing(torch.nn.Module):
        def forward(self, image, reference=None):
            return torch.zeros_like(image[:, :1])

    loader = DataLoader(data, batch_size=4)
    scores, pics = score_segmenters({"oracle": Oracle(), "nothing": Nothing()}, loader)
    assert scores["oracle"] == {"iou": 1.0, "f1": 1.0, "n": 6}
    assert scores["nothing"]["iou"] == 0.0 and scores["nothing"]["f1"] == 0.0
    rows = table_rows({("white", "clean"): scores})
    write_table(rows, tmp_path)
    assert "| white | clean | 1.0 | 1.0 | 0.0 | 0.0 | 6 |" in (tmp_path / "segmentation.md").read_text()
    assert (tmp_path / "segmentation.csv").read_text().startswith("background,corruption,oracle_iou")
    png = save_segmentation_grid(tmp_path / "grid.png", pics["image"], pics["masks"], pics["target"])
    assert png.stat().st_size > 100


def test_colorize_mask_is_blue_background_red_robot():
    rgb = colorize_mask(torch.tensor([[[[0.0, 1.0]]]]))
    assert rgb[0, :, 0, 0].tolist() == [0.0, 0.0, 1.0]
    assert rgb[0, :, 0, 1].tolist() == [1.0, 0.0, 0.0]


class _Halve(torch.nn.Module):
    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x * 0.5


def test_learning_rate_decays_over_steps_and_input_denoiser_runs_on_batches():
    module = SegmenterModule(width=2, depth=1, lr=1e-2, lr_final=1e-4, decay_steps=4)
    assert module.training_progress(0) == 0.0
    assert module.training_progress(2) == pytest.approx(0.5)
    assert module.training_progress(10) == 1.0  # clamped: ends at lr_final
    opt = module.configure_optimizers()
    sched = opt["lr_scheduler"]["scheduler"]
    for _ in range(4):
        opt["optimizer"].step()
        sched.step()
    assert opt["optimizer"].param_groups[0]["lr"] == pytest.approx(1e-4)

    batch = {"image": torch.ones(1, 3, 4, 4), "reference": torch.ones(1, 3, 4, 4), "mask": torch.ones(1, 1, 4, 4)}
    assert module.prepare_batch(batch) is batch  # no denoiser: untouched
    module.set_input_denoiser(_Halve())
    out = module.prepare_batch(batch)
    assert torch.equal(out["image"], torch.full((1, 3, 4, 4), 0.5))
    assert torch.equal(out["reference"], torch.full((1, 3, 4, 4), 0.5))
    assert torch.equal(out["mask"], batch["mask"]) and torch.equal(batch["image"], torch.ones(1, 3, 4, 4))
    assert not any(k.startswith("_input_denoiser") for k in module.state_dict())  # never saved


def test_time_boxed_training_ends_at_the_final_learning_rate():
    module = SegmenterModule(width=2, depth=1, lr=1e-2, lr_final=1e-3)
    trainer = L.Trainer(
        accelerator="cpu",
        max_steps=10**6,
        max_time={"seconds": 2},
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
    )
    trainer.fit(module, DataLoader(_Frames(2, size=16), batch_size=2))
    assert trainer.optimizers[0].param_groups[0]["lr"] == pytest.approx(1e-3, rel=0.05)


def test_input_denoiser_on_a_fraction_of_the_training_samples():
    module = SegmenterModule(width=2, depth=1)
    with pytest.raises(ValueError):
        module.set_input_denoiser(_Halve(), fraction=0.0)
    module.set_input_denoiser(_Halve(), fraction=0.5)
    torch.manual_seed(0)
    batch = {"image": torch.ones(64, 3, 4, 4), "reference": torch.ones(64, 3, 4, 4), "mask": torch.ones(64, 1, 4, 4)}
    out = module.prepare_batch(batch, 0.5)
    halved = out["image"].flatten(1)[:, 0] == 0.5
    assert 10 < int(halved.sum()) < 54  # a random share, per sample
    assert torch.equal(out["reference"].flatten(1)[:, 0] == 0.5, halved)  # same samples as the images
    assert torch.equal(out["image"][~halved], torch.ones(int((~halved).sum()), 3, 4, 4))
    assert torch.equal(batch["image"], torch.ones(64, 3, 4, 4))  # the input batch is left alone
    assert torch.equal(module.prepare_batch(batch)["image"], torch.full((64, 3, 4, 4), 0.5))  # validation: all


def test_train_denoise_fraction_from_the_config():
    from omegaconf import OmegaConf

    from selfmodel.segment.build import train_denoise_fraction

    for value, expected in ((False, 0.0), (True, 1.0), (0.5, 0.5), (None, 0.0)):
        assert train_denoise_fraction(OmegaConf.create({"model": {"train_denoise": value}})) == expected
    with pytest.raises(ValueError):
        train_denoise_fraction(OmegaConf.create({"model": {"train_denoise": 1.5}}))


def test_the_shipped_segmenter_fits_its_config_and_another_width_is_named(tmp_path):
    from types import SimpleNamespace

    from selfmodel.segment.build import build_segmenter
    from selfmodel.segment.learned import DEFAULT_CHECKPOINT
    from selfmodel.segment.net import OPTIONAL_NET_KEYS
    from tests.helpers import compose_config

    trained = torch.load(DEFAULT_CHECKPOINT, map_location="cpu", weights_only=False)
    data = SimpleNamespace(motion_cue=False)
    cfg = compose_config(tmp_path, tmp_path, ["model=segmenter", f"ckpt_path={DEFAULT_CHECKPOINT}"])
    module = build_segmenter(cfg, data, trained=trained)
    written = {**OPTIONAL_NET_KEYS, **trained["hyper_parameters"]}  # keys a checkpoint may lack: their defaults
    assert module.net_config() == {k: written[k] for k in module.net_config()}
    cfg = compose_config(tmp_path, tmp_path, ["model=segmenter", "model.module.width=8"])
    with pytest.raises(ValueError, match=r"width=12 in the checkpoint, 8 in the config\): add model.module.width=12$"):
        build_segmenter(cfg, data, trained=trained)

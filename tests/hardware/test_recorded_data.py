import numpy as np
import pytest
import torch

from hardware.recording import read_recording
from selfmodel.background.composited import WhiteBackground
from selfmodel.corrupt.noise import GaussianNoise
from selfmodel.data.recorded import RecordedDataModule, split_counts
from selfmodel.segment.color import color_threshold_mask


def _dm(path, **kw):
    return RecordedDataModule(str(path), resolution=32, batch_size=4, eval_batch_size=4, progress=False, **kw)


def test_batch_has_the_documented_keys_shapes_and_values(sim_recording):
    dm = _dm(sim_recording)
    dm.setup()
    batch = next(iter(dm.train_dataloader()))
    assert batch["q"].shape == (4, 4) and batch["q"].dtype == torch.float32
    for key in ("image", "clean"):
        assert batch[key].shape == (4, 3, 32, 32) and batch[key].dtype == torch.float32
        assert batch[key].min() >= 0.0 and batch[key].max() <= 1.0
    assert batch["mask"].shape == (4, 1, 32, 32) and set(batch["mask"].unique().tolist()) <= {0.0, 1.0}
    assert batch["mask"].sum() > 0
    torch.testing.assert_close(batch["mask"], color_threshold_mask(batch["clean"]))
    assert batch["ee"].shape == (4, 3) and torch.isnan(batch["ee"]).all()
    assert batch["index"].shape == (4,)
    torch.testing.assert_close(batch["image"], batch["clean"])  # no noise configured
    rec = read_recording(sim_recording)
    frame = dm.split_indices["train"][int(batch["index"][0])]
    torch.testing.assert_close(batch["q"][0], torch.from_numpy(rec.q[frame]))
    clean = torch.from_numpy(rec.load_frame(frame)).permute(2, 0, 1).float() / 255
    torch.testing.assert_close(batch["clean"][0], clean)


def test_split_is_reproducible_disjoint_and_scaled(sim_recording):
    a, b, c = _dm(sim_recording), _dm(sim_recording), _dm(sim_recording, seed=1)
    for dm in (a, b, c):
        dm.setup()
    assert a.counts == {"train": 14, "val": 3, "test": 3}  # 8000/2000/2000 scaled to 20 frames
    all_idx = np.concatenate([a.split_indices[s] for s in ("train", "val", "test")])
    assert sorted(all_idx.tolist()) == list(range(20))
    for s in ("train", "val", "test"):
        np.testing.assert_array_equal(a.split_indices[s], b.split_indices[s])
    assert any((a.split_indices[s] != c.split_indices[s]).any() for s in ("train", "test"))
    assert _dm(sim_recording, fractions=(0.5, 0.25, 0.25)).counts == {"train": 10, "val": 5, "test": 5}
    assert split_counts(100, (50, 10, 10), None) == [50, 10, 10]
    with pytest.raises(ValueError, match="at least 3 frames"):
        split_counts(2, (8000, 2000, 2000), None)


def test_same_seed_same_batches_with_noise_and_background(sim_recording):
    def batches(seed):
        dm = _dm(sim_recording, seed=seed, noise=GaussianNoise(sigma=25.0), background=WhiteBackground(0.8))
        dm.setup()
        return [b["image"] for b in dm.train_dataloader()]

    first, again, other = batches(0), batches(0), batches(1)
    assert all(torch.equal(x, y) for x, y in zip(first, again, strict=True))
    assert not torch.equal(first[0], other[0])


def test_background_replaces_everything_but_the_dark_links(sim_recording):
    dm = _dm(sim_recording, background=WhiteBackground(0.5))
    batch = dm.dataset("test")[0]
    robot = batch["mask"].bool().expand(3, -1, -1)
    assert torch.all(batch["clean"][~robot] == 0.5)
    assert torch.all(batch["clean"][robot] < 0.35)


def test_resize_and_bad_inputs(sim_recording, tmp_path):
    dm = RecordedDataModule(str(sim_recording), resolution=16, batch_size=2, progress=False)
    assert dm.dataset("val")[0]["image"].shape == (3, 16, 16)
    assert dm.camera.resolution == 16
    with pytest.raises(FileNotFoundError, match="does not exist"):
        RecordedDataModule(str(tmp_path / "missing"))
    with pytest.raises(ValueError, match="mask_threshold"):
        _dm(sim_recording, mask_threshold=1.5)

import numpy as np
import pytest
import torch

from selfmodel.data.sim import SimDataModule


def test_batches_follow_the_sample_contract(tiny_datamodule):
    batch = next(iter(tiny_datamodule.train_dataloader()))
    assert batch["q"].shape == (8, 4)
    assert batch["image"].shape == batch["clean"].shape == (8, 3, 32, 32)
    assert batch["mask"].shape == (8, 1, 32, 32)
    assert batch["ee"].shape == (8, 3)
    assert batch["image"].min() >= 0 and batch["image"].max() <= 1
    assert set(batch["mask"].unique().tolist()) <= {0.0, 1.0}
    assert (batch["q"].abs() <= np.pi / 2 + 1e-6).all()


def test_second_setup_reuses_the_cache_and_a_new_resolution_renders_again(tiny_datamodule, tmp_path):
    cache = tiny_datamodule.cache_dir
    again = SimDataModule(
        resolution=32, n_train=48, n_val=8, n_test=12, seed=3, cache_dir=cache, progress=False
    )
    again.setup()
    assert again.rendered_splits == []
    np.testing.assert_array_equal(again.renders["test"].rgb, tiny_datamodule.renders["test"].rgb)
    other = SimDataModule(
        resolution=24, n_train=48, n_val=8, n_test=12, seed=3, cache_dir=cache, progress=False
    )
    other.setup()
    assert other.rendered_splits == ["train", "val", "test"]
    assert other.renders["train"].rgb.shape[1:3] == (24, 24)


class _AddOne(torch.nn.Module):
    """A test corruption: adds uniform noise drawn from the given generator."""

    def forward(self, x, generator=None):
        return (x + 0.1 * torch.rand(x.shape, generator=generator)).clamp(0, 1)


def test_noise_is_fixed_per_test_sample_and_fresh_per_training_epoch(tiny_datamodule):
    dm = tiny_datamodule
    dm_noise = SimDataModule(
        resolution=32,
        n_train=48,
        n_val=8,
        n_test=12,
        seed=3,
        cache_dir=dm.cache_dir,
        noise=_AddOne(),
        progress=False,
    )
    dm_noise.setup()
    t1 = dm_noise.dataset("test")[5]["image"]
    t2 = dm_noise.dataset("test")[5]["image"]
    torch.testing.assert_close(t1, t2)
    train = dm_noise.dataset("train")
    assert not torch.equal(train[(5, 0)]["image"], train[(5, 1)]["image"])
    torch.testing.assert_close(train[(5, 1)]["image"], train[(5, 1)]["image"])


def test_a_fixed_image_set_gives_every_epoch_epoch_zero_s_frame(tiny_datamodule):
    dm = SimDataModule(resolution=32, n_train=48, n_val=8, n_test=12, seed=3, cache_dir=tiny_datamodule.cache_dir,
                       noise=_AddOne(), progress=False, fresh_each_epoch=False)
    fresh = SimDataModule(resolution=32, n_train=48, n_val=8, n_test=12, seed=3,
                          cache_dir=tiny_datamodule.cache_dir, noise=_AddOne(), progress=False)
    train = dm.dataset("train")
    assert dm.dataset("train") is train  # one dataset per split, so its kept frames serve every loader
    later = train[(5, 3)]
    assert later["epoch"] == 0
    torch.testing.assert_close(later["image"], fresh.dataset("train")[(5, 0)]["image"])
    torch.testing.assert_close(train[(5, 0)]["image"], later["image"])
    loader = dm.train_dataloader()
    loader.sampler.set_epoch(2)
    batch = next(iter(loader))
    assert (batch["epoch"] == 0).all()
    fresh_loader = fresh.train_dataloader()
    fresh_loader.sampler.set_epoch(2)
    assert (next(iter(fresh_loader))["epoch"] == 2).all()


def test_bad_sizes_fail_with_one_clear_message():
    with pytest.raises(ValueError, match="data.resolution"):
        SimDataModule(resolution=0)
    with pytest.raises(ValueError, match="data.n_train"):
        SimDataModule(n_train=-5)

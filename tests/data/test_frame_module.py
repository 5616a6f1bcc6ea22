"""The base of the frame data modules: the seeded split, the shared checks, a file module built on it, and the
config check reading the shared settings (``**settings: Unpack[FrameSettings]``) as named parameters."""

import numpy as np
import pytest

from selfmodel.config.values import _parameters
from selfmodel.data.frame_module import (
    FileFrameModule,
    FrameSettings,
    check_count,
    check_radius,
    permuted_splits,
    split_counts,
)
from selfmodel.data.npz import NpzDataModule
from selfmodel.data.recorded import RecordedDataModule
from selfmodel.data.sim import SimDataModule
from selfmodel.run.config_check import ConfigError, check_config
from tests.helpers import TINY, compose_config


def test_permuted_splits_partition_the_frames_and_follow_the_seed():
    counts = {"train": 7, "val": 2, "test": 3}
    a, again, other = (permuted_splits(12, counts, s, 97) for s in (0, 0, 1))
    assert {k: len(v) for k, v in a.items()} == counts
    np.testing.assert_array_equal(np.sort(np.concatenate(list(a.values()))), np.arange(12))
    assert all(np.array_equal(a[k], again[k]) for k in a)
    assert any(not np.array_equal(a[k], other[k]) for k in a)
    assert any(not np.array_equal(a[k], permuted_splits(12, counts, 0, 96)[k]) for k in a)  # stream per format
    assert all(np.all(np.diff(v) > 0) for v in a.values())  # sorted: the file's order within a split


def test_shared_checks_name_the_key():
    assert check_count("batch_size", 4, 1) == 4 and check_radius(None) is None and check_radius(0.3) == 0.3
    with pytest.raises(ValueError, match=r"^data.resolution must be an integer >= 8, got True$"):
        check_count("resolution", True, 8)
    with pytest.raises(ValueError, match=r"^data.workspace_radius must be > 0 metres, got -0.1$"):
        check_radius(-0.1)
    assert split_counts(10, (8000, 2000, 2000), None) == [8, 1, 1]  # val, test scaled to 10 (>= 1); train: the rest


class _Stripes(FileFrameModule):
    """A file module with a known answer: frame k is a vertical bar at column k, q = k."""

    split_stream, no_simulator = 5, "stripes have no simulator"

    def __init__(self, n: int, **settings) -> None:
        super().__init__(8, **settings)
        self.n = n
        self.counts = dict(zip(("train", "val", "test"), split_counts(n, (n - 2, 1, 1), None), strict=True))

    def frame_count(self) -> int:
        return self.n

    def read_frames(self):
        robot = np.zeros((self.n, 8, 8), bool)
        robot[np.arange(self.n), :, np.arange(self.n) % 8] = True
        rgb = np.where(robot[..., None], 0, 255).astype(np.uint8).repeat(3, -1)
        return np.arange(self.n, dtype=np.float32)[:, None], rgb, robot

    def derived_workspace_radius(self) -> float:
        return 0.5


def test_a_file_module_only_says_where_its_frames_come_from():
    dm = _Stripes(6, seed=2, batch_size=2)
    dm.setup()
    for split, idx in dm.split_indices.items():
        renders = dm.renders[split]
        np.testing.assert_array_equal(renders.q[:, 0], idx)  # each frame keeps its own angle and mask
        assert all(renders.robot_mask[j][:, k % 8].all() for j, k in enumerate(idx))
        assert np.isnan(renders.ee).all() and np.array_equal(renders.geometry_mask, renders.robot_mask)
    sample = dm.dataset("test")[0]
    k = int(dm.split_indices["test"][0])
    assert sample["q"].item() == k and sample["mask"][0, :, k].all() and sample["image"][:, 0, k].max() == 0
    assert len(next(iter(dm.train_dataloader()))["q"]) == 2
    assert dm.workspace_radius == 0.5 and dm.virtual_frame() is None
    assert getattr(dm, "simulator", None) is None
    with pytest.raises(ValueError, match=r"^data.batch_size must be an integer >= 1, got 0$"):
        _Stripes(6, batch_size=0)


@pytest.mark.parametrize("cls", [SimDataModule, NpzDataModule, RecordedDataModule])
def test_the_config_check_sees_every_shared_setting(cls):
    params, takes_any = _parameters(cls)
    assert not takes_any and set(FrameSettings.__annotations__) <= set(params)


@pytest.mark.parametrize("data", [[], ["data=recorded", "data.path=rec"], ["data=npz", "data.path=f.npz"]])
def test_a_misspelt_or_mistyped_shared_setting_is_refused(tmp_path, data):
    small = [] if "data=npz" in data else TINY  # TINY sets split sizes, which an npz file's fractions replace
    cfg = compose_config(tmp_path / "run", tmp_path / "cache", small + data + ["+data.batch_sise=4"])
    with pytest.raises(ConfigError, match=r"^data.batch_sise is not a setting of \w+DataModule \(data\); allowed: "):
        check_config(cfg, "train")
    cfg = compose_config(tmp_path / "run", tmp_path / "cache", small + data + ["data.motion_cue=3"])
    with pytest.raises(ConfigError, match=r"^data.motion_cue must be true or false, got 3$"):
        check_config(cfg, "train")

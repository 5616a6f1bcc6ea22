"""SelfSimRobot's npz format: reading, checking, the exporter's round trip and the data module."""

import subprocess
import sys

import numpy as np
import pytest
import torch

from selfmodel.data.export_npz import export_arrays, main
from selfmodel.data.npz import NpzData, NpzDataModule, read_npz, write_npz
from selfmodel.data.sim import SimDataModule


def _toy(n=50, size=32, dof=4, seed=0):
    g = np.random.default_rng(seed)
    images = np.zeros((n, size, size), np.float32)
    for k in range(n):
        r, c = g.integers(4, size - 8, 2)
        images[k, r : r + 4, c : c + 3] = 1.0
    images[:, -4:, 12:20] = 1.0  # a base: the same pixels in every frame
    return NpzData(images, g.uniform(-90, 90, (n, dof)), 0.5 * size / np.tan(np.radians(21.0)))


def test_data_module_reads_masks_angles_camera_and_split(tmp_path):
    data = _toy()
    path = write_npz(tmp_path / "toy.npz", data)
    dm = NpzDataModule(str(path), progress=False)
    dm.setup()
    assert dm.n_joints == 4 and {k: len(v) for k, v in dm.renders.items()} == {"train": 39, "val": 1, "test": 10}
    every = np.sort(np.concatenate(list(dm.split_indices.values())))
    np.testing.assert_array_equal(every, np.arange(50))
    assert abs(dm.camera.fovy_deg - 42.0) < 1e-9 and dm.camera.position == (1.0, 0.0, 0.0)
    s = dm.dataset("test")[3]
    k = dm.split_indices["test"][3]
    np.testing.assert_array_equal(s["mask"][0].numpy(), data.images[k])  # the mask is the image itself
    torch.testing.assert_close(s["image"], 1.0 - s["mask"].expand(3, -1, -1))  # black robot on white
    np.testing.assert_allclose(s["q"].numpy(), np.radians(data.angles[k]), rtol=1e-6)
    assert 0.05 < dm.workspace_radius <= 0.4
    # Another seed draws another split; the same seed the same one.
    other = NpzDataModule(str(path), seed=1, progress=False)
    other.setup()
    assert not np.array_equal(other.split_indices["test"], dm.split_indices["test"])
    again = NpzDataModule(str(path), progress=False)
    again.setup()
    np.testing.assert_array_equal(again.split_indices["test"], dm.split_indices["test"])


def test_noise_applies_as_to_recorded_frames(tmp_path):
    from selfmodel.corrupt.noise import GaussianNoise

    path = write_npz(tmp_path / "toy.npz", _toy())
    dm = NpzDataModule(str(path), noise=GaussianNoise(sigma=25), progress=False)
    s = dm.dataset("train")[0]
    assert (s["image"] - s["clean"]).abs().mean() > 0.03 and s["mask"].sum() > 0


def test_exporter_round_trips_exactly(tmp_path):
    sim_dm = SimDataModule(n_train=6, n_val=2, n_test=2, cache_dir=None, progress=False, mask_base=True,
                           resolution=32)
    first = tmp_path / "first.npz"
    write_npz(first, export_arrays(sim_dm))
    a = read_npz(first)
    assert a.images.shape == (10, 32, 32) and set(np.unique(a.images)) <= {0.0, 1.0}
    q = np.concatenate([sim_dm.renders[s].q for s in ("train", "val", "test")]).astype(np.float64)
    np.testing.assert_array_equal(a.angles, np.degrees(q))
    second = tmp_path / "second.npz"
    assert main([f"out={second}", "data=npz", f"data.path={first}"]) == 0
    with np.load(first) as x, np.load(second) as y:
        assert x.files == y.files
        for key in x.files:
            np.testing.assert_array_equal(x[key], y[key])
            assert x[key].dtype == y[key].dtype


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda d: d.pop("angles"), "no key 'angles'"),
        (lambda d: d["angles"].__setitem__((3, 1), np.nan), "angles row 3 is not finite"),
        (lambda d: d["images"].__setitem__((2, 0, 0), 1.5), r"images must be floats in \[0, 1\].*image 2"),
        (lambda d: d.__setitem__("angles", d["angles"][:-1]), "50 images but 49 rows of angles"),
        (lambda d: d.__setitem__("focal", np.array(-3.0)), "focal must be one positive number"),
    ],
)
def test_bad_files_fail_with_one_line(tmp_path, edit, message):
    d = _toy()
    arrays = {"images": d.images.copy(), "angles": d.angles.copy(), "focal": np.array(d.focal)}
    edit(arrays)
    path = tmp_path / "bad.npz"
    np.savez(path, **arrays)
    with pytest.raises(ValueError, match=message):
        read_npz(path)


def test_cli_error_is_one_line(tmp_path):
    out = subprocess.run([sys.executable, "-m", "selfmodel.data.export_npz", f"out={tmp_path / 'x.npz'}", "data=npz",
                          f"data.path={tmp_path / 'missing.npz'}"], capture_output=True, text=True)
    assert out.returncode == 2
    assert out.stderr.strip().count("\n") == 0 and "missing.npz" in out.stderr

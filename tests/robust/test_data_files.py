"""Corrupt or inconsistent data files are refused in one line naming the file: SelfSimRobot npz files (strings,
no frames, an empty file, radians in a file that says degrees, and other corrupt forms), and labelled folders
whose frames, masks and joints.csv rows do not match one to one."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from selfmodel.data.labelled import read_labelled, write_labelled
from selfmodel.data.npz import NpzDataModule, read_npz

ROOT = Path(__file__).resolve().parents[2]


def _arrays(n: int = 12, size: int = 16, dof: int = 4, seed: int = 0) -> dict:
    g = np.random.default_rng(seed)
    images = np.zeros((n, size, size), np.float32)
    for k in range(n):
        r, c = g.integers(2, size - 6, 2)
        images[k, r : r + 4, c : c + 3] = 1.0
    return {"images": images, "angles": g.uniform(-90, 90, (n, dof)), "focal": np.array(20.8)}


def _save(path: Path, **edits) -> Path:
    arrays = _arrays()
    for key, value in edits.items():
        if value is None:
            arrays.pop(key)
        else:
            arrays[key] = value
    np.savez(path, **arrays)
    return path


def _one_line_naming(err: BaseException, path: Path) -> str:
    text = str(err)
    assert "\n" not in text and str(path) in text, text
    return text


# the cases, then corrupt forms it does not list
NPZ_CASES = {
    "angles_as_strings": (lambda p: _save(p, angles=_arrays()["angles"].astype(str)), r"angles must be numbers"),
    "zero_frames": (lambda p: _save(p, images=np.zeros((0, 16, 16), np.float32), angles=np.zeros((0, 4))),
                    r"holds 0 frames"),
    "empty_file": (lambda p: p.write_bytes(b"") and p, r"is empty \(0 bytes\)"),
    "radians_in_a_degrees_file": (lambda p: _save(p, angles=np.radians(_arrays()["angles"])),
                                  r"look like radians.*data.angle_units=radians"),
    "text_file": (lambda p: p.write_text("images,angles\n1,2\n") and p, r"is not a readable \.npz"),
    "truncated_zip": (lambda p: p.write_bytes(_save(p).read_bytes()[:300]) and p, r"is not a readable \.npz"),
    "pickled_angles": (lambda p: _save(p, angles=np.array([object()] * 12)), r"is not a readable \.npz"),
    "bool_angles": (lambda p: _save(p, angles=np.ones((12, 4), bool)), r"angles must be numbers"),
    "complex_angles": (lambda p: _save(p, angles=_arrays()["angles"] + 1j), r"angles must be numbers"),
    "string_images": (lambda p: _save(p, images=np.full((12, 16, 16), "1")), r"images must be numbers"),
    "string_focal": (lambda p: _save(p, focal=np.array("wide")), r"focal must be one positive number"),
    "two_frames": (lambda p: _save(p, images=_arrays()["images"][:2], angles=_arrays()["angles"][:2]),
                   r"holds 2 frames"),
    "no_robot_anywhere": (lambda p: _save(p, images=np.zeros((12, 16, 16), np.float32)), r"no robot pixel"),
    "robot_not_inverted": (lambda p: _save(p, images=1.0 - _arrays()["images"]), r"robot = 1 on 0.*1 - images"),
    "never_moves": (lambda p: _save(p, angles=np.full((12, 4), 30.0)), r"the angles never change"),
    "a_folder": (lambda p: p.mkdir() or p, r"is a folder, not a file"),
}


@pytest.mark.parametrize("case", list(NPZ_CASES))
def test_a_corrupt_npz_is_refused_in_one_line_naming_the_file(tmp_path, case):
    make, message = NPZ_CASES[case]
    path = tmp_path / "bad.npz"
    make(path)
    with pytest.raises(ValueError, match=message) as info:
        read_npz(path)
    _one_line_naming(info.value, path)


def test_radians_said_as_radians_train_and_degrees_said_as_radians_are_refused(tmp_path):
    degrees = _save(tmp_path / "deg.npz")
    radians = _save(tmp_path / "rad.npz", angles=np.radians(_arrays()["angles"]))
    said = read_npz(radians, angle_units="radians")
    np.testing.assert_allclose(said.angles, read_npz(degrees).angles)  # held in degrees, as the format's
    dm = NpzDataModule(str(radians), angle_units="radians", progress=False)
    np.testing.assert_allclose(dm.joint_limits, NpzDataModule(str(degrees), progress=False).joint_limits)
    with pytest.raises(ValueError, match=r"data.angle_units=radians but .* look like degrees") as info:
        read_npz(degrees, angle_units="radians")
    _one_line_naming(info.value, degrees)
    with pytest.raises(ValueError, match=r"data.angle_units must be degrees or radians, got 'grad'"):
        read_npz(degrees, angle_units="grad")


def test_the_command_line_names_the_empty_file_in_one_line(tmp_path):
    empty = tmp_path / "empty.npz"
    empty.write_bytes(b"")
    res = subprocess.run([sys.executable, str(ROOT / "train.py"), "data=npz", f"data.path={empty}",
                          f"hydra.run.dir={tmp_path / 'run'}", f"paths.cache_dir={tmp_path / 'cache'}"],
                         capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert res.returncode == 2, res.stderr[-2000:]
    assert "Traceback" not in res.stderr
    assert res.stderr.strip().splitlines()[-1] == (f"error: data.path={empty} is empty (0 bytes), not a "
                                                   "SelfSimRobot .npz")


# -- labelled folders: frames, masks and joints.csv rows one to one ----------------------------------------------
@pytest.fixture()
def labelled(tmp_path) -> Path:
    g = np.random.default_rng(0)
    frames = g.integers(0, 255, (4, 12, 12, 3), dtype=np.uint8)
    masks = np.zeros((4, 12, 12), bool)
    masks[:, 4:8, 4:8] = True
    return write_labelled(tmp_path / "set", frames, masks, g.uniform(-1, 1, (4, 4)).astype(np.float32),
                          families=["a", "a", "b", "b"])


def _drop_row(folder: Path, index: int, name: str = "joints.csv") -> None:
    lines = (folder / name).read_text().splitlines()
    (folder / name).write_text("\n".join(line for line in lines if not line.startswith(f"{index},")) + "\n")


def test_a_frame_without_a_joints_row_is_refused(labelled):
    _drop_row(labelled, 2)
    with pytest.raises(ValueError, match=r"frames/000002.png has no row in .*joints.csv") as info:
        read_labelled(labelled)
    _one_line_naming(info.value, labelled / "frames" / "000002.png")


def test_a_joints_row_without_a_frame_is_refused(labelled):
    (labelled / "frames" / "000001.png").unlink()
    with pytest.raises(FileNotFoundError, match=r"frames/000001.png is missing \(joints.csv lists its index\)"):
        read_labelled(labelled)


def test_a_mask_without_a_row_and_a_stray_image_are_refused(labelled):
    (labelled / "masks" / "000009.png").write_bytes((labelled / "masks" / "000000.png").read_bytes())
    with pytest.raises(ValueError, match=r"masks/000009.png has no row in .*joints.csv"):
        read_labelled(labelled)
    (labelled / "masks" / "000009.png").unlink()
    (labelled / "frames" / "frame_7.jpg").write_bytes(b"\xff\xd8")
    with pytest.raises(ValueError, match=r"frames/frame_7.jpg is not a frame of this folder"):
        read_labelled(labelled)
    (labelled / "frames" / "frame_7.jpg").unlink()
    (labelled / "frames" / ".DS_Store").write_bytes(b"")  # hidden files are not frames
    assert len(read_labelled(labelled)) == 4


def test_a_family_row_without_a_frame_is_refused(labelled):
    with open(labelled / "families.csv", "a") as f:
        f.write("7,c\n")
    with pytest.raises(ValueError, match=r"families.csv: index 7 has no row in .*joints.csv"):
        read_labelled(labelled)

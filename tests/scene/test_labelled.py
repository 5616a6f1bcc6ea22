"""Labelled image folders: round trip, one-line errors naming the file, scoring per family, the exporter."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from selfmodel.background.scene_families import SCENE_FAMILIES
from selfmodel.data.export_labelled import main as export_main
from selfmodel.data.labelled import LabelledDataModule, read_labelled, write_labelled
from sim.arm import ArmSimulator
from tests.helpers import compose_config


def _set(n: int = 4, size: int = 24, dof: int = 4):
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 256, (n, size, size, 3), dtype=np.uint8)
    masks = np.zeros((n, size, size), bool)
    for k in range(n):
        masks[k, 5 + k : 15, 8:12] = True
    q = rng.uniform(-1, 1, (n, dof)).astype(np.float32)
    return frames, masks, q


@pytest.fixture
def folder(tmp_path) -> Path:
    frames, masks, q = _set()
    return write_labelled(tmp_path / "set", frames, masks, q, ["dark", "dark", "motion", "lab"])


def test_write_then_read_round_trips(folder):
    frames, masks, q = _set()
    s = read_labelled(folder)
    assert np.array_equal(s.frames, frames) and np.array_equal(s.masks, masks)
    assert np.allclose(s.q, q) and s.families == ["dark", "dark", "motion", "lab"]
    assert sorted(p.name for p in (folder / "masks").iterdir())[0] == "000000.png"
    with pytest.raises(ValueError, match="already exists"):
        write_labelled(folder, frames, masks, q)


def test_a_missing_mask_fails_naming_the_file(folder):
    (folder / "masks" / "000002.png").unlink()
    with pytest.raises(FileNotFoundError, match=r"masks/000002\.png is missing"):
        read_labelled(folder)


def test_a_mask_of_the_wrong_size_fails_naming_the_file(folder):
    cv2.imwrite(str(folder / "masks" / "000001.png"), np.zeros((10, 12), np.uint8))
    with pytest.raises(ValueError, match=r"masks/000001\.png: the mask is 12x10 but its frame is 24x24"):
        read_labelled(folder)


def test_mask_values_other_than_0_and_255_fail_naming_the_file(folder):
    bad = np.zeros((24, 24), np.uint8)
    bad[3, 3] = 128
    cv2.imwrite(str(folder / "masks" / "000003.png"), bad)
    with pytest.raises(ValueError, match=r"masks/000003\.png: mask values must be 0 or 255, found 128"):
        read_labelled(folder)


def test_bad_tables_fail_naming_the_file(folder):
    (folder / "families.csv").write_text("index,family\n0,dark\n")
    with pytest.raises(ValueError, match=r"families\.csv: frame 1 .* has no family"):
        read_labelled(folder)
    (folder / "families.csv").unlink()
    (folder / "joints.csv").write_text("index,q0\n0,nan\n")
    with pytest.raises(ValueError, match=r"joints\.csv line 2"):
        read_labelled(folder)
    (folder / "joints.csv").unlink()
    with pytest.raises(FileNotFoundError, match=r"joints\.csv is missing"):
        read_labelled(folder)


def test_datamodule_serves_a_test_split_per_family(folder):
    dm = LabelledDataModule(str(folder), resolution=16, progress=False)
    dm.setup()
    assert dm.renders["test"].rgb.shape == (4, 16, 16, 3)
    loaders = dm.family_loaders()
    assert list(loaders) == ["dark", "motion", "lab"]
    assert sum(len(b["image"]) for b in loaders["dark"]) == 2
    with pytest.raises(ValueError, match="held-out test set"):
        dm.train_dataloader()


def test_export_then_evaluate_the_shipped_segmenter_per_family(tmp_path):
    out = tmp_path / "scenes"
    cmd = [sys.executable, "-m", "selfmodel.data.export_labelled", f"out={out}", "families=[dark,occluded]",
           "per_family=3", "resolution=32", "width=64", "height=48", "workers=1", "textures=procedural",
           "texture_size=16", "textures_per_family=1"]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    s = read_labelled(out)
    assert len(s) == 6 and s.families == ["dark"] * 3 + ["occluded"] * 3 and s.masks.any()
    bad = subprocess.run([*cmd[:3], f"out={tmp_path / 'x'}", "families=[nope]"], capture_output=True,
                         text=True, timeout=120)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "nope" in bad.stderr

    from selfmodel.run.evaluate import evaluate

    cfg = compose_config(tmp_path / "eval", tmp_path / "cache", [
        "model=segmenter", "ckpt_path=selfmodel/segment/weights/segmenter.ckpt", "data=labelled",
        f"data.path={out}", "data.resolution=32", "data.progress=false", "logger=none",
    ])
    metrics = evaluate(cfg)
    for fam in ("dark", "occluded"):
        for key in ("iou", "f1", "color_iou", "color_f1"):
            assert 0.0 <= metrics[f"test/{fam}/{key}"] <= 1.0
    assert (tmp_path / "eval" / "segmentation_dark.png").is_file()
    table = (tmp_path / "eval" / "segmentation.md").read_text()
    assert "family:dark" in table and "family:occluded" in table and "labelled:scenes" in table


def test_clean_frames_are_served_in_process_and_corrupted_ones_by_the_workers(folder):
    clean = LabelledDataModule(path=str(folder), resolution=24, num_workers=1, progress=False)
    clean.setup()
    assert clean.test_dataloader().num_workers == 0
    noisy = LabelledDataModule(path=str(folder), resolution=24, num_workers=1, progress=False, apply_noise=True)
    noisy.setup()
    assert noisy.test_dataloader().num_workers == 1


def test_export_takes_scene_and_sensor_settings_all_off_is_the_white_wall(tmp_path, capsys):
    """``+scene.*`` / ``+sensor.*`` reach every family: with every part and effect off the written frames of
    every family (those with their own arm colours, lights and sensor ranges too) are the white-wall renders of
    their joints; an unknown setting or a bad value fails in one line naming the key as typed."""
    out = tmp_path / "plain"
    off = ["+scene.backdrops=[0,0]", "+scene.table=false", "+scene.clutter_behind=[0,0]",
           "+scene.clutter_front=[0,0]", "+scene.lights=[0,0]", "+scene.arm_colours=[]", "+scene.camera_shift_m=0",
           "+scene.camera_rotation_deg=0", "+scene.fov_jitter_deg=0", "+sensor.enabled=[]"]
    small = ["per_family=2", "resolution=32", "width=32", "height=32", "workers=1", "textures=procedural",
             "texture_size=16", "textures_per_family=1"]
    families = f"families=[{','.join(SCENE_FAMILIES)}]"
    assert export_main([f"out={out}", families, *small, *off]) == 0
    s = read_labelled(out)
    with ArmSimulator(resolution=32) as sim:
        white = sim.render_many(s.q)
    assert np.array_equal(s.frames, white.rgb)
    assert np.array_equal(s.masks, white.robot_mask)
    assert export_main([f"out={tmp_path / 'lit'}", "families=[random]", *small]) == 0
    assert not np.array_equal(read_labelled(tmp_path / "lit").frames, white.rgb[:2])  # the defaults: a scene

    bad = subprocess.run([sys.executable, "-m", "selfmodel.data.export_labelled", f"out={tmp_path / 'x'}",
                          "+scene.clutter_in_front=[0,0]"], capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "scene.clutter_in_front" in bad.stderr
    assert "background." not in bad.stderr
    assert not (tmp_path / "x").exists()
    for arg, says in (("+scene.table=maybe", "scene.table must be true or false"),
                      ("+scene.arm_colours=black", "scene.arm_colours must be a list"),
                      ("+sensor.gamma=[3,1]", "sensor.gamma = [3.0, 1.0] must satisfy"),
                      ("scene=5", "scene must be a mapping")):
        capsys.readouterr()
        assert export_main([f"out={tmp_path / 'x'}", arg]) == 2, arg
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and says in err and "background.scene." not in err, (arg, err)
        assert not (tmp_path / "x").exists()

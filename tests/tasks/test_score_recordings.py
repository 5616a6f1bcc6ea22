"""python -m selfmodel.tasks.score_recordings: a folder of recordings scored stage by stage."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
import torch

from selfmodel.data.labelled import write_labelled
from selfmodel.segment.net import NET_KEYS, SegmenterNet
from selfmodel.tasks.score_recordings import main
from sim import ArmSimulator

SMALL_MODEL = ["model.module.field.width=16", "model.module.field.num_frequencies=4",
               "model.module.renderer.num_samples=8", "model.module.rays_per_image=32", "model.module.warmup_steps=2",
               "data.resolution=32", "data.batch_size=8"]  # virtual_frame_prior: auto, as a user gets it


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    root = tmp_path_factory.mktemp("recs")
    with ArmSimulator(resolution=32) as sim:
        q = sim.sample_valid_poses(30, 0)
        out = [sim.render(x) for x in q]
    frames = np.stack([o.rgb for o in out])
    masks = np.stack([o.robot_mask for o in out])
    recordings = ["long"] * 20 + ["short"] * 10
    families = ["white"] * 30
    path = write_labelled(root / "set", frames, masks, q.astype(np.float32), families, recordings)
    torch.manual_seed(0)
    net = SegmenterNet(pe_bands=0, width=4, depth=2, motion="plate")
    hparams = {"pe_bands": 0, "motion_cue": False, "motion_input": "diff", "width": 4, "depth": 2,
               "recording_cue": True}
    assert set(NET_KEYS) <= set(hparams)
    ckpt = root / "rec.ckpt"
    torch.save({"hyper_parameters": hparams, "state_dict": {f"net.{k}": v for k, v in net.state_dict().items()}}, ckpt)
    return path, ckpt


def test_every_recording_is_scored_by_stage_and_the_long_one_gets_the_loop(folder, tmp_path):
    path, ckpt = folder
    out = tmp_path / "scored"
    assert main([f"data.path={path}", f"segment.ckpt_path={ckpt}", "segment.passes=2", f"out_dir={out}",
                 "loop.min_frames=15",
                 "loop.minutes=0.05", "model.module.recording_rounds=[0.5]", *SMALL_MODEL]) == 0
    rows = list(csv.DictReader((out / "recordings.csv").open()))
    stages = {(r["recording"], r["stage"]) for r in rows}
    assert {("0", "pass1"), ("0", "pass2"), ("0", "final"), ("0", "training_round0"), ("1", "pass1")} <= stages
    assert ("1", "final") not in stages  # 10 frames: below loop.min_frames
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["test/n"] == 30 and metrics["test/recordings"] == 2 and 0 <= metrics["test/iou"] <= 1
    assert "test/white/iou" in metrics and (out / "families.csv").is_file()


def test_a_folder_without_recordings_is_refused_in_one_line(tmp_path, capsys):
    frames = np.zeros((3, 8, 8, 3), np.uint8)
    path = write_labelled(tmp_path / "plain", frames, np.zeros((3, 8, 8), bool), np.zeros((3, 4), np.float32))
    assert main([f"data.path={path}", f"out_dir={tmp_path / 'o'}"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "has no recordings.csv" in err and "\n" not in err

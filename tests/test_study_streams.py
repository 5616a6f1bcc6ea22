"""No leakage: the study presets' jobs draw their poses, backgrounds, scenes and corruptions from random streams that
the shipped segmenter's training run never drew from (its own config, recorded in its checkpoint, says which)."""

from pathlib import Path

import numpy as np
import pytest
import torch

from selfmodel.background.scene import SCENE_STREAM
from selfmodel.data.dataset import BACKGROUND_STREAM, NOISE_STREAM, REFERENCE_NOISE_STREAM, REFERENCE_STREAM
from selfmodel.data.seeding import SPLITS, sample_seed
from selfmodel.segment.learned import DEFAULT_CHECKPOINT
from sim.arm import ArmSimulator
from tests.helpers import compose_config

PRESETS = ("paper_grid", "paper_grid_converged", "paper_grid_levels", "paper_grid_task_aware")
POSE_STREAM = 99  # selfmodel.data.sim.SimDataModule.poses
FRAME_STREAMS = (BACKGROUND_STREAM, NOISE_STREAM, REFERENCE_STREAM, REFERENCE_NOISE_STREAM, SCENE_STREAM)


@pytest.fixture(scope="module")
def segmenter_data():
    """The data node of the shipped segmenter's training run and the epochs it can have drawn."""
    ckpt = torch.load(DEFAULT_CHECKPOINT, map_location="cpu", weights_only=False)
    cfg = ckpt["selfmodel"]["config"]
    data = cfg["data"]
    steps = int(cfg["trainer"]["max_steps"])
    epochs = -(-steps * int(data["batch_size"]) // int(data["n_train"]))  # every epoch it could have reached
    return data, epochs


def grid_data(preset: str, seed: int, tmp_path: Path) -> dict:
    cfg = compose_config(tmp_path, tmp_path, [f"experiment={preset}", f"seed={seed}"])
    return {"seed": int(cfg.data.seed), "n_train": int(cfg.data.n_train), "n_val": int(cfg.data.n_val),
            "n_test": int(cfg.data.n_test), "fresh": bool(cfg.data.fresh_each_epoch)}


def frame_seeds(seed: int, counts: dict[str, int], epochs: int) -> set[int]:
    """Every per-frame stream seed a data module of ``seed`` draws (background, noise, motion-cue frames, scenes)."""
    out = set()
    for split, n in counts.items():
        for i in range(n):
            for epoch in range(epochs if split == "train" else 1):
                out.update(sample_seed(seed, split, i, epoch, stream) for stream in FRAME_STREAMS)
    return out


def test_the_study_jobs_draw_nothing_the_shipped_segmenter_drew(segmenter_data, tmp_path):
    seg, seg_epochs = segmenter_data
    seg_counts = {"train": int(seg["n_train"]), "val": int(seg["n_val"]), "test": int(seg["n_test"])}
    jobs = {(p, s): grid_data(p, s, tmp_path) for p in PRESETS for s in (0, 1, 2)}
    assert {j["seed"] for j in jobs.values()} == {1000, 1001, 1002}  # data.seed = seed + 1000
    assert int(seg["seed"]) not in {j["seed"] for j in jobs.values()}

    # the pose streams (one per data seed and split) are other streams
    seg_pose_streams = {sample_seed(int(seg["seed"]), split, 0, stream=POSE_STREAM) for split in SPLITS}
    grid_pose_streams = {sample_seed(j["seed"], split, 0, stream=POSE_STREAM)
                         for j in jobs.values() for split in SPLITS}
    assert not seg_pose_streams & grid_pose_streams

    # ... and the poses themselves: not one pose of a study job is a pose the segmenter saw
    sim = ArmSimulator("intact", 8)
    seg_poses = np.concatenate([
        sim.sample_valid_poses(n, rng=sample_seed(int(seg["seed"]), split, 0, stream=POSE_STREAM))
        for split, n in seg_counts.items()])
    largest = max(jobs.values(), key=lambda j: j["n_train"] + j["n_val"] + j["n_test"])
    for seed in sorted({j["seed"] for j in jobs.values()}):
        counts = {"train": largest["n_train"], "val": largest["n_val"], "test": largest["n_test"]}
        poses = np.concatenate([sim.sample_valid_poses(n, rng=sample_seed(seed, split, 0, stream=POSE_STREAM))
                                for split, n in counts.items()])
        nearest = torch.cdist(torch.from_numpy(poses), torch.from_numpy(seg_poses)).min()
        assert float(nearest) > 1e-4, seed

    # every per-frame stream (backgrounds, corruptions, motion-cue frames, scene draws) is another stream too
    seg_frames = frame_seeds(int(seg["seed"]), seg_counts, seg_epochs)
    for seed in sorted({j["seed"] for j in jobs.values()}):
        job = next(j for j in jobs.values() if j["seed"] == seed)
        assert not job["fresh"]  # one corrupted image per pose: epoch 0 alone
        counts = {"train": largest["n_train"], "val": largest["n_val"], "test": largest["n_test"]}
        assert not frame_seeds(seed, counts, 1) & seg_frames, seed


def test_without_the_study_stream_the_grid_would_train_on_the_segmenters_poses(segmenter_data):
    # what the study stream prevents: the same data seed draws the same poses, so a grid job at data.seed 0
    # trains its self-model on the first poses the segmenter was trained on
    seg, _ = segmenter_data
    sim = ArmSimulator("intact", 8)
    rng = lambda: sample_seed(int(seg["seed"]), "train", 0, stream=POSE_STREAM)  # noqa: E731
    seg_train = sim.sample_valid_poses(int(seg["n_train"]), rng=rng())
    grid_train = sim.sample_valid_poses(200, rng=rng())
    assert np.array_equal(grid_train, seg_train[:200])

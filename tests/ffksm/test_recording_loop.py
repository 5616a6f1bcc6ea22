"""The self-model from one recording: its frames segmented as a whole, then again with its own silhouettes."""

from __future__ import annotations

import lightning as L
import numpy as np
import pytest
import torch
import torch.nn.functional as F
from torch import nn

from selfmodel.data.labelled import LabelledDataModule, write_labelled
from selfmodel.ffksm import evaluate as ffksm_evaluate
from selfmodel.ffksm.module import FFKSMModule
from selfmodel.ffksm.recording_loop import RecordingRounds
from selfmodel.metrics.mask import mask_iou
from selfmodel.pipeline import MaskPipeline
from selfmodel.run.evaluate import evaluate
from selfmodel.run.train import train
from selfmodel.segment.color import color_threshold_mask
from selfmodel.training.lightning_data import TrainingData
from sim import ArmSimulator
from sim.camera_file import camera_to_mapping
from tests.helpers import TINY, compose_config
from tests.sim.robots import two_dof_mjcf


class NoisyRecordingSegmenter(nn.Module):
    """A stand-in segmenter of recordings with a known behaviour: alone, the arm's dark pixels with a fifth of
    them dropped and a small false blob in every frame (drawn per frame); with a prior, the prior's arm (> 0.5)
    where it lies near what it found alone."""

    segments_recordings = True

    def __init__(self) -> None:
        super().__init__()
        self.calls: list[bool] = []

    def forward(self, image: torch.Tensor, reference=None) -> torch.Tensor:
        return color_threshold_mask(image, 0.35)

    def segment_recording(self, images, prior=None, rounds=None) -> torch.Tensor:
        self.calls.append(prior is not None)
        g = torch.Generator().manual_seed(len(images))
        found = color_threshold_mask(images, 0.35)
        found = found * (torch.rand(found.shape, generator=g) > 0.2).float()
        n, _, h, w = found.shape
        yy, xx = torch.meshgrid(torch.arange(h), torch.arange(w), indexing="ij")
        centre = torch.rand(n, 2, generator=g) * torch.tensor([h, w])
        blob = ((yy - centre[:, :1, None]) ** 2 + (xx - centre[:, 1:, None]) ** 2 < 3).float()[:, None]
        found = torch.maximum(found, blob)
        if prior is None:
            return found
        near = F.max_pool2d(found, 5, stride=1, padding=2)
        return ((prior > 0.5).float() * near).clamp(0, 1)


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    with ArmSimulator(resolution=32) as sim:
        q = sim.sample_valid_poses(160, 0)
        out = [sim.render(x) for x in q]
    frames = np.stack([o.rgb for o in out])
    masks = np.stack([o.robot_mask for o in out])
    return write_labelled(tmp_path_factory.mktemp("rec") / "one_room", frames, masks, q.astype(np.float32), None,
                          ["room"] * len(q))


def test_the_loop_raises_the_training_masks_iou_round_over_round(recording, monkeypatch):
    """The loop on a recording, with a self-model that renders the true silhouette of each pose (an oracle: what
    a converged self-model gives): the second round's masks are better than the first's, and they are the ones
    the self-model learns from."""
    dm = LabelledDataModule(str(recording), resolution=32, fractions=(0.8, 0.1, 0.1), batch_size=16,
                            eval_batch_size=16, progress=False)
    assert dm.recordings("train") is not None
    q_train, truth, _ = dm.split_truth("train")
    segmenter = NoisyRecordingSegmenter()
    torch.manual_seed(0)
    model = FFKSMModule(camera=camera_to_mapping(dm.camera),
                        field=dict(width=16, num_frequencies=4, virtual_frame_prior=True),
                        renderer=dict(num_samples=8, workspace_radius=dm.workspace_radius),
                        pipeline=MaskPipeline(segmenter=segmenter), recording_rounds=[0.5], warmup_steps=2,
                        rays_per_image=32, decay_steps=8)

    def oracle(q, **kwargs):
        rows = [int(torch.nonzero((q_train == x).all(1)).flatten()[0]) for x in q]
        return truth[rows]

    monkeypatch.setattr(model, "render_images", oracle)
    L.Trainer(max_steps=8, accelerator="cpu", logger=False, enable_checkpointing=False,
              enable_progress_bar=False, enable_model_summary=False, num_sanity_val_steps=0,
              limit_val_batches=0).fit(model, datamodule=TrainingData(dm))
    assert segmenter.calls == [False, True]  # before the first step, then once with the self-model's prior
    first, second = model.round_ious
    assert second > first + 0.1, model.round_ious
    index = torch.arange(dm.counts["train"])
    kept = torch.stack([model.train_masks._masks[int(i)] for i in index]).float()
    assert float(mask_iou(kept, truth)) == pytest.approx(second, abs=1e-6)


def test_rounds_fire_once_each_at_their_share():
    rounds = RecordingRounds([0.3, 0.6])
    fired = [rounds.due(p) for p in (0.0, 0.31, 0.32, 0.7, 0.99)]
    assert fired == [False, True, False, True, False]
    late = RecordingRounds([0.3, 0.6])
    assert late.due(0.8) and not late.due(0.9)  # a resumed run past both shares: one round, not two
    with pytest.raises(ValueError, match="recording_rounds must be increasing shares in"):
        RecordingRounds([0.7, 0.2])


def test_train_py_learns_from_a_recordings_frames_and_joints_never_its_masks(tmp_path):
    """``train.py pipeline=ours data=labelled data.path=REC`` (the documented command, the virtual
    frame decided on the data): the same recording with its masks wiped (and no ``data.robot``) trains the same
    self-model bit for bit; the masks it has score the run, and ``data.robot`` adds the 3-D scores."""
    with ArmSimulator(resolution=32) as sim:
        q = sim.sample_valid_poses(40, 1)
        out = [sim.render(x) for x in q]
    frames = np.stack([o.rgb for o in out])
    masks = np.stack([o.robot_mask for o in out])
    states, metrics = [], []
    tiny = [o for o in TINY if not o.startswith(("data.n_", "data.val_subset"))]  # the folder sets the sizes
    for name, kept, robot in (("labelled", masks, ["data.robot=sim/arm.xml"]), ("wiped", np.zeros_like(masks), [])):
        folder = write_labelled(tmp_path / name, frames, kept, q.astype(np.float32), None, [0] * len(q))
        run = tmp_path / f"run_{name}"
        overrides = [*tiny, "pipeline=ours", "data=labelled", f"data.path={folder}",
                     "model.module.recording_rounds=[0.5]", *robot]  # the shipped segmenter of recordings
        metrics.append(train(compose_config(run, tmp_path / "cache", overrides)))
        state = torch.load(run / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False)["state_dict"]
        states.append({k: v for k, v in state.items() if k.startswith("field.")})
    assert states[0].keys() == states[1].keys() and states[0]
    assert all(torch.equal(states[0][k], states[1][k]) for k in states[0])
    assert metrics[0]["test/mask_mse"] != metrics[1]["test/mask_mse"]  # the folder's masks are what scores it
    assert 0.0 <= metrics[0]["train/round0_mask_iou"] <= 1.0
    assert 0.0 <= metrics[0]["test/voxel_iou"] <= 1.0 and metrics[0]["test/ee_error_m"] >= 0.0
    assert "test/voxel_iou" not in metrics[1]
    # scored apart from its training (evaluate.py): the training frames' masks are the recording's first round
    scored = evaluate(compose_config(tmp_path / "scored", tmp_path / "cache", [
        *overrides[:-1], f"data.path={tmp_path / 'labelled'}", "data.robot=sim/arm.xml",
        f"ckpt_path={tmp_path / 'run_labelled' / 'checkpoints' / 'last.ckpt'}"]))
    assert scored["test/train_mask_iou"] == pytest.approx(metrics[0]["train/round0_mask_iou"], abs=1e-6)
    assert scored["test/mask_mse"] == pytest.approx(metrics[0]["test/mask_mse"], rel=1e-5)


def test_a_robot_file_with_other_joints_than_the_folder_is_refused_in_one_line(tmp_path):
    q = np.zeros((3, 4), np.float32)
    folder = write_labelled(tmp_path / "set", np.zeros((3, 8, 8, 3), np.uint8), np.zeros((3, 8, 8), bool), q)
    two = two_dof_mjcf(tmp_path / "two.xml")
    with pytest.raises(ValueError, match=r"data.robot .*two.xml has 2 joints, .*joints.csv 4: name the robot file"):
        LabelledDataModule(str(folder), robot=str(two), fractions=(0.8, 0.1, 0.1))


def test_the_second_protocol_segments_each_test_recording_as_a_whole():
    """The pipeline's masks of the test frames (``test/mask_mse_vs_pipeline``): a segmenter of recordings gets
    each recording's frames together and in index order, whatever order the batches come in."""

    class Recorder(nn.Module):
        segments_recordings = True

        def __init__(self) -> None:
            super().__init__()
            self.seen: list[list[int]] = []

        def forward(self, image, reference=None):
            raise AssertionError("a recording must not be segmented frame by frame")

        def segment_recording(self, images, prior=None, rounds=None):
            self.seen.append([round(float(v) * 10) for v in images[:, 0, 0, 0]])
            return (images[:, :1] > 0.25).float()

    class Module:
        device = torch.device("cpu")

        def __init__(self, segmenter) -> None:
            self.pipeline = MaskPipeline(segmenter=segmenter)

    frames = (torch.arange(6, dtype=torch.float32) / 10).reshape(6, 1, 1, 1).expand(6, 3, 2, 2).contiguous()
    batches = [{"image": frames[k : k + 2], "index": torch.arange(k, k + 2)} for k in (4, 0, 2)]
    rec = Recorder()
    masks, shown = ffksm_evaluate.test_pipeline_masks(Module(rec), batches, 1, np.array([0, 1, 0, 1, 0, 1]))
    assert rec.seen == [[0, 2, 4], [1, 3, 5]]
    assert masks[:, 0, 0, 0].tolist() == [False, False, False, True, True, True] and shown.shape[0] == 1


def test_a_held_out_folder_with_data_robot_has_its_end_effectors(tmp_path):
    """data.robot on a folder that is all test frames (its training split empty): every frame's end-effector is
    the robot's own for its joint angles."""
    with ArmSimulator(resolution=16) as sim:
        q = sim.sample_valid_poses(3, 2)
        frames = np.stack([sim.render(x).rgb for x in q])
        tips = np.stack([sim.end_effector(x) for x in q])
    folder = write_labelled(tmp_path / "set", frames, np.zeros((3, 16, 16), bool), q.astype(np.float32))
    dm = LabelledDataModule(str(folder), resolution=16, robot="sim/arm.xml", progress=False)
    dm.setup()
    assert len(dm.renders["train"].ee) == 0
    assert np.allclose(dm.renders["test"].ee, tips, atol=1e-6)

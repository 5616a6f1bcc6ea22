"""The self-model from one recording: its frames segmented as a whole, then again with its own silhouettes."""

from __future__ import annotations

import lightning as L
import numpy as np
import pytest
import torch
import torch.nn.functional as F
from torch import nn

from selfmodel.data.labelled import LabelledDataModule, write_labelled
from selfmodel.ffksm.module import FFKSMModule
from selfmodel.ffksm.recording_loop import RecordingRounds
from selfmodel.metrics.mask import mask_iou
from selfmodel.pipeline import MaskPipeline
from selfmodel.segment.color import color_threshold_mask
from selfmodel.training.lightning_data import TrainingData
from sim import ArmSimulator
from sim.camera_file import camera_to_mapping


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

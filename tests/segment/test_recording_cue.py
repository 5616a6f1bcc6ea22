"""The recording cue: its input channels, the prior, a network trained on toy recordings, recordings scored whole."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from selfmodel.background.plate import background_plate
from selfmodel.metrics.mask import mask_iou
from selfmodel.segment.learned import LearnedSegmenter
from selfmodel.segment.module import SegmenterModule
from selfmodel.segment.net import SegmenterNet, plate_features
from selfmodel.segment.prior import perturbed_prior
from selfmodel.segment.recording import RecordingSegmenter, recording_segmenter
from sim import ArmSimulator

SIZE = 24


def toy_recording(g: torch.Generator, n: int) -> tuple[torch.Tensor, torch.Tensor]:
    """A room (a smooth random picture with dark blobs, the same in every frame) and a dark bar, the arm, turning
    about the picture's centre: frames (n, 3, S, S) and the bar's masks (n, 1, S, S)."""
    coarse = torch.rand(1, 3, 4, 4, generator=g)
    room = torch.nn.functional.interpolate(coarse, size=(SIZE, SIZE), mode="bilinear", align_corners=False)
    yy, xx = torch.meshgrid(torch.arange(SIZE) - SIZE / 2, torch.arange(SIZE) - SIZE / 2, indexing="ij")
    for _ in range(2):  # dark clutter, as dark as the arm
        cy, cx = (torch.rand(2, generator=g) - 0.5) * SIZE
        room = torch.where(((yy - cy) ** 2 + (xx - cx) ** 2 < 6)[None, None], torch.zeros(1), room)
    angles = torch.rand(n, generator=g) * math.pi
    frames, masks = room.repeat(n, 1, 1, 1), torch.zeros(n, 1, SIZE, SIZE)
    for k, a in enumerate(angles.tolist()):
        along = xx * math.cos(a) + yy * math.sin(a)
        across = -xx * math.sin(a) + yy * math.cos(a)
        bar = (along.abs() < SIZE / 2.5) & (across.abs() < 1.5)
        masks[k, 0] = bar.float()
        frames[k, :, bar] = 0.05
    return frames, masks


def _batch(g: torch.Generator, recordings: int = 4, n: int = 8) -> dict:
    frames, masks, plates = [], [], []
    for _ in range(recordings):
        f, m = toy_recording(g, n)
        exclude = torch.nn.functional.max_pool2d(m, 3, stride=1, padding=1) > 0.5
        use = exclude if bool(torch.rand(1, generator=g) < 0.5) else None
        plate, support = background_plate(f, use, window=n, stride=2)
        frames.append(f)
        masks.append(m)
        plates.append(torch.cat([plate, support], dim=1))
    frames, masks, plates = torch.cat(frames), torch.cat(masks), torch.cat(plates)
    return {"image": frames, "mask": masks, "plate": plates[:, :3], "plate_support": plates[:, 3:]}


@pytest.fixture(scope="module")
def trained() -> SegmenterNet:
    torch.manual_seed(0)
    module = SegmenterModule(pe_bands=0, width=6, depth=2, recording_cue=True, prior_share=0.5, lr=1e-2,
                             lr_final=1e-2, dice_weight=1.0)
    opt = torch.optim.Adam(module.parameters(), lr=1e-2)
    g = torch.Generator().manual_seed(1)
    module.train()
    for step in range(80):
        batch = _batch(g)
        module._trainer = None
        prior = module._training_prior({**batch, "body": batch["mask"]}) if step % 2 else None
        logits = module.net(batch["image"], torch.cat([batch["plate"], batch["plate_support"]], 1), prior)
        loss = module._loss(logits, batch["mask"])
        opt.zero_grad()
        loss.backward()
        opt.step()
    return module.net.eval()


def test_the_cue_channels_and_their_checks():
    image = torch.rand(2, 3, 8, 8)
    plate = torch.cat([torch.rand(2, 3, 8, 8), torch.ones(2, 1, 8, 8)], 1)
    none = plate_features(image, plate, None)
    assert none.shape == (2, 9, 8, 8) and float(none[:, 7:].abs().max()) == 0.0  # no prior: zeros, flag 0
    given = plate_features(image, plate, torch.full((2, 1, 8, 8), 0.7))
    assert torch.allclose(given[:, 7], torch.full((2, 8, 8), 0.7)) and float(given[:, 8].min()) == 1.0
    assert torch.allclose(given[:, 3:6], (image - plate[:, :3]).abs())
    with pytest.raises(ValueError, match="the plate must be"):
        plate_features(image, plate[:, :3], None)
    with pytest.raises(ValueError, match="the prior must be"):
        plate_features(image, plate, torch.zeros(2, 3, 8, 8))
    with pytest.raises(ValueError, match="pass its recording's plate"):
        SegmenterNet(pe_bands=0, width=4, motion="plate")(image)
    with pytest.raises(ValueError, match="recording_cue and model.module.motion_cue cannot both be on"):
        SegmenterModule(recording_cue=True, motion_cue=True)


def test_the_prior_is_the_body_degraded_and_stays_in_range():
    body = torch.zeros(16, 1, 32, 32)
    body[:, :, 6:26, 14:18] = 1.0
    prior = perturbed_prior(body, torch.Generator().manual_seed(0))
    assert prior.shape == body.shape and float(prior.min()) >= 0 and float(prior.max()) <= 1
    iou = torch.stack([mask_iou(prior[k : k + 1] > 0.5, body[k : k + 1]) for k in range(16)])
    assert float(iou.mean()) > 0.3 and float(iou.min()) < 0.95  # near the body, and not the body itself
    again = perturbed_prior(body, torch.Generator().manual_seed(0))
    assert torch.equal(prior, again)


def test_a_true_prior_gives_the_true_mask_back_and_a_plate_beats_the_frame_alone(trained):
    g = torch.Generator().manual_seed(7)
    frames, masks = toy_recording(g, 12)
    seg = RecordingSegmenter(trained, passes=2, window=12, stride=2)
    alone = seg(frames)
    with_plate = seg.segment_recording(frames)
    with_truth = seg.segment_recording(frames, prior=masks)
    iou = {k: float(mask_iou(v, masks)) for k, v in
           (("alone", alone), ("plate", with_plate), ("truth", with_truth))}
    assert iou["truth"] > 0.9, iou
    assert iou["plate"] > iou["alone"] + 0.05, iou


def test_each_pass_is_kept_and_a_single_frame_is_segmented_alone(trained):
    frames, _ = toy_recording(torch.Generator().manual_seed(3), 6)
    seg = RecordingSegmenter(trained, passes=3, window=6, stride=2)
    rounds: list = []
    out = seg.segment_recording(frames, rounds=rounds)
    assert len(rounds) == 3 and torch.equal(rounds[-1], out)
    assert seg.segment_recording(frames[:1]).shape == (1, 1, SIZE, SIZE)
    with pytest.raises(ValueError, match="trained with the recording cue"):
        RecordingSegmenter(SegmenterNet(pe_bands=0, width=4))
    with pytest.raises(ValueError, match="segment.passes must be an integer >= 1"):
        RecordingSegmenter(trained, passes=0)


def test_the_shipped_recording_segmenter_loads_and_finds_a_moving_dark_arm_on_a_still_room():
    # segment=recording's default checkpoint: a recording-cue network, segmenting a whole recording in one pass
    seg = recording_segmenter()
    assert seg.net.motion == "plate" and seg.passes == 1
    g = torch.Generator().manual_seed(0)
    room = 0.55 + 0.2 * torch.rand(1, 3, 64, 64, generator=g)
    frames, truth = room.repeat(12, 1, 1, 1), torch.zeros(12, 1, 64, 64)
    for i in range(12):  # a dark bar sweeping across a still, textured room
        x = 8 + 4 * i
        frames[i, :, 20:44, x : x + 6] = 0.08
        truth[i, :, 20:44, x : x + 6] = 1
    masks = seg.segment_recording(frames)
    assert masks.shape == truth.shape
    assert mask_iou(masks, truth) > 0.5


def test_frames_without_a_recording_get_the_single_frame_segmenters_masks_exactly():
    """segment=recording on single images (white wall, clutter): segment=learned's shipped masks, bit for bit;
    with frame_ckpt_path=None the recording network reads an empty plate instead."""
    with ArmSimulator(resolution=48) as sim:
        frames = torch.from_numpy(np.stack([sim.render(q).rgb for q in sim.sample_valid_poses(4, 3)]))
    images = frames.permute(0, 3, 1, 2).float() / 255
    learned = LearnedSegmenter("default")(images)
    assert torch.equal(recording_segmenter()(images), learned)
    alone = recording_segmenter(frame_ckpt_path=None, frame_share=0)
    assert alone.frames is None and not torch.equal(alone(images), learned)
    with pytest.raises(ValueError, match="segment.frame_share=0 with segment.frame_ckpt_path=null"):
        recording_segmenter(frame_ckpt_path=None)

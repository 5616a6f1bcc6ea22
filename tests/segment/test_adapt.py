"""Adaptation to a recording (selfmodel/segment/adapt.py): pseudo-labels, their loss, and a fine-tuned copy that
fits a recording's labels."""

import math

import numpy as np
import pytest
import torch

from selfmodel.metrics.mask import mask_iou
from selfmodel.segment.adapt import adapt_to_recording, balanced_pseudo_label_loss, confident_labels
from selfmodel.segment.evaluate import recording_masks, recording_settings
from selfmodel.segment.net import SegmenterNet, logits_to_mask
from selfmodel.segment.recording import RecordingSegmenter


def _toy_recording(n: int = 8, size: int = 16) -> tuple[torch.Tensor, torch.Tensor]:
    """A grey room with a dark bar (the arm) at a different column in each frame."""
    images = torch.full((n, 3, size, size), 0.6)
    masks = torch.zeros(n, 1, size, size)
    for k in range(n):
        col = 2 + (k * 5) % (size - 5)
        images[k, :, 3:13, col : col + 3] = 0.1
        masks[k, :, 3:13, col : col + 3] = 1
    return images, masks


def test_a_prior_vetoes_confident_labels_it_disagrees_with():
    prob = torch.tensor([[0.95, 0.95, 0.02, 0.02]]).reshape(1, 1, 1, 4)
    prior = torch.tensor([[1.0, 0.0, 1.0, 0.0]]).reshape(1, 1, 1, 4)
    label, known = confident_labels(prob, prior=prior, prior_px=0)
    assert label.flatten().tolist() == [1.0, 0.0, 0.0, 0.0]
    assert known.flatten().tolist() == [1.0, 0.0, 0.0, 1.0]


def test_confident_labels_refuse_thresholds_out_of_order():
    with pytest.raises(ValueError, match="low < high"):
        confident_labels(torch.rand(1, 1, 2, 2), low=0.6, high=0.4)


def test_the_balanced_loss_of_undecided_logits_is_log_two_and_unknown_pixels_do_not_count():
    logits = torch.zeros(1, 2, 2, 2)
    label = torch.tensor([1.0, 0.0, 0.0, 0.0]).reshape(1, 1, 2, 2)
    known = torch.tensor([1.0, 1.0, 0.0, 0.0]).reshape(1, 1, 2, 2)
    assert balanced_pseudo_label_loss(logits, label, known).item() == pytest.approx(math.log(2))
    wrong = logits.clone()
    wrong[0, 1, 1, :] = 50.0  # confidently arm on the unknown pixels: no change
    assert balanced_pseudo_label_loss(wrong, label, known).item() == pytest.approx(math.log(2))


def test_the_adapted_copy_fits_the_recordings_labels_and_the_network_is_unchanged():
    torch.manual_seed(0)
    images, masks = _toy_recording()
    net = SegmenterNet(pe_bands=1, width=4, depth=1, motion="plate").eval()
    before = {k: v.clone() for k, v in net.state_dict().items()}
    plates = torch.cat([torch.full_like(images, 0.6), torch.ones_like(masks)], dim=1)
    known = torch.ones_like(masks)
    iou0 = mask_iou(logits_to_mask(net(images, plates)), masks).mean().item()
    tuned = adapt_to_recording(net, images, plates, masks, known, steps=60, batch=4, lr=1e-2)
    with torch.no_grad():
        iou1 = mask_iou(logits_to_mask(tuned(images, plates)), masks).mean().item()
    assert iou1 > 0.9 > iou0
    assert all(torch.equal(before[k], v) for k, v in net.state_dict().items())


def test_adaptation_is_a_last_pass_of_the_recording_segmenter():
    net = SegmenterNet(pe_bands=1, width=4, depth=1, motion="plate").eval()
    images, _ = _toy_recording()
    rounds: list = []
    masks = RecordingSegmenter(net, passes=1, adapt_steps=2).segment_recording(images, rounds=rounds)
    assert len(rounds) == 2 and torch.equal(masks, rounds[-1])
    with pytest.raises(ValueError, match="segment.adapt_steps"):
        RecordingSegmenter(net, adapt_steps=-1)


def test_scoring_keeps_the_adapted_pass_beside_the_plain_ones():
    net = SegmenterNet(pe_bands=1, width=4, depth=1, motion="plate").eval()
    images, _ = _toy_recording()
    seg = RecordingSegmenter(net, passes=2, adapt_steps=2)
    rounds: dict = {}
    out = recording_masks(seg, [{"image": images[:4]}, {"image": images[4:]}], np.zeros(len(images)), rounds=rounds)
    assert set(rounds) == {0, 1, "adapted", "plate_threshold"} and torch.equal(out, rounds["adapted"])
    assert recording_settings({"recording": {"adapt_steps": 20, "adapt_lr": 1e-3}})["adapt_steps"] == 20
    with pytest.raises(ValueError, match="model.evaluation.recording.adapt is not a setting"):
        recording_settings({"recording": {"adapt": 1}})


def _constant_net(arm_logit: float, motion: str = "none") -> SegmenterNet:
    """A network whose every pixel has logits (0, arm_logit): probability of arm sigmoid(arm_logit)."""
    net = SegmenterNet(pe_bands=1, width=4, depth=1, motion=motion).eval()
    with torch.no_grad():
        net.head.weight.zero_()
        net.head.bias.copy_(torch.tensor([0.0, arm_logit]))
    return net


def test_a_frame_share_blends_the_single_frame_networks_probability_into_every_pass():
    # recording network: p = sigmoid(-1) = 0.269; single-frame network: p = sigmoid(2) = 0.881
    net, frame_net = _constant_net(-1.0, "plate"), _constant_net(2.0)
    images, _ = _toy_recording()
    for share, arm in ((0.0, 0.0), (0.3, 0.0), (0.4, 1.0)):  # 0.6 * 0.269 + 0.4 * 0.881 = 0.514 > 0.5
        seg = RecordingSegmenter(net, passes=2, frame_net=frame_net, frame_share=share)
        masks = seg.segment_recording(images)
        assert torch.equal(masks, torch.full_like(masks, arm)), share
    with pytest.raises(ValueError, match=r"segment.frame_share must be a number in \[0, 1\)"):
        RecordingSegmenter(net, frame_net=frame_net, frame_share=1.0)
    with pytest.raises(ValueError, match="needs a single-frame network"):
        RecordingSegmenter(net, frame_share=0.4)

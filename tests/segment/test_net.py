"""The learned segmenter's network: input channels, positional encoding values, shapes, bad arguments."""

from __future__ import annotations

import math

import pytest
import torch

from selfmodel.segment.net import SegmenterNet, logits_to_mask, motion_features


@pytest.mark.parametrize("bands", [1, 3, 6])
def test_positional_encoding_has_stated_channels_and_values(bands):
    net = SegmenterNet(pe_bands=bands)
    h, w = 6, 10
    image = torch.rand(2, 3, h, w)
    x = net.inputs(image)
    assert x.shape == (2, 3 + 2 * (1 + 2 * bands), h, w)
    assert torch.equal(x[:, :3], image)
    pe = x[0, 3:]
    # channel order: [x, y, sin(pi x), sin(pi y), cos(pi x), cos(pi y), sin(2 pi x), ...]
    i, j = 4, 7
    cx, cy = (j + 0.5) / w * 2 - 1, (i + 0.5) / h * 2 - 1
    assert pe[0, i, j] == pytest.approx(cx)
    assert pe[1, i, j] == pytest.approx(cy)
    for k in range(bands):
        f = 2**k * math.pi
        assert pe[2 + 4 * k, i, j] == pytest.approx(math.sin(f * cx), abs=1e-5)
        assert pe[3 + 4 * k, i, j] == pytest.approx(math.sin(f * cy), abs=1e-5)
        assert pe[4 + 4 * k, i, j] == pytest.approx(math.cos(f * cx), abs=1e-5)
        assert pe[5 + 4 * k, i, j] == pytest.approx(math.cos(f * cy), abs=1e-5)


def test_pe_off_and_motion_channels():
    image, ref = torch.rand(1, 3, 8, 8), torch.rand(1, 3, 8, 8)
    assert SegmenterNet(pe_bands=0).inputs(image).shape[1] == 3
    diff = SegmenterNet(pe_bands=0, motion="diff").inputs(image, ref)
    assert torch.allclose(diff[:, 3:], (image - ref).abs())
    both = SegmenterNet(pe_bands=0, motion="both").inputs(image, ref)
    assert torch.equal(both[:, 3:], ref)
    with pytest.raises(ValueError, match="pass a reference frame"):
        SegmenterNet(motion="diff")(image)
    with pytest.raises(ValueError, match="must match image"):
        motion_features(image, ref[:, :, :4], "diff")


@pytest.mark.parametrize("size", [(100, 100), (37, 51)])
def test_logits_keep_full_resolution(size):
    net = SegmenterNet(pe_bands=2, width=4, depth=3).eval()
    out = net(torch.rand(2, 3, *size))
    assert out.shape == (2, 2, *size)
    mask = logits_to_mask(out)
    assert mask.shape == (2, 1, *size) and set(mask.unique().tolist()) <= {0.0, 1.0}


def test_bad_arguments_fail_clearly():
    with pytest.raises(ValueError, match="pe_bands must be >= 0"):
        SegmenterNet(pe_bands=-1)
    with pytest.raises(ValueError, match="motion must be one of"):
        SegmenterNet(motion="flow")
    with pytest.raises(ValueError, match="depth must be in 1..4"):
        SegmenterNet(depth=7)
    with pytest.raises(ValueError, match=r"expected an image of shape \(B, 3, H, W\)"):
        SegmenterNet()(torch.rand(1, 4, 8, 8))


def test_input_normalisation_known_answers_and_invariances():
    from selfmodel.segment.net import InputNorm, normalise_input

    x = torch.rand(3, 3, 9, 7)
    assert normalise_input(x, "none") is x
    y = normalise_input(x, "image", eps=0.0)
    torch.testing.assert_close(y.mean(dim=(1, 2, 3)), torch.zeros(3), atol=1e-5, rtol=0)
    torch.testing.assert_close(y.std(dim=(1, 2, 3), correction=0), torch.ones(3), atol=1e-5, rtol=0)
    # exposure (gain + offset of the frame) leaves "image" unchanged; a gain per channel (white balance) "channel"
    torch.testing.assert_close(normalise_input(0.4 * x + 0.2, "image", 0.0), y, atol=1e-4, rtol=0)
    wb = torch.tensor([1.3, 1.0, 0.7]).view(1, 3, 1, 1)
    torch.testing.assert_close(normalise_input(wb * x, "channel", 0.0), normalise_input(x, "channel", 0.0),
                               atol=1e-4, rtol=0)
    assert not torch.allclose(normalise_input(wb * x, "image", 0.0), y, atol=1e-3)
    flat = torch.full((1, 3, 4, 4), 0.3)
    assert torch.equal(normalise_input(flat, "channel"), torch.zeros_like(flat))  # eps: a flat frame stays 0
    assert torch.equal(InputNorm("channel")(x), normalise_input(x, "channel"))
    with pytest.raises(ValueError, match="input_norm"):
        normalise_input(x, "percentile")
    with pytest.raises(ValueError, match="input_norm"):
        SegmenterNet(input_norm="bad")


def test_the_network_normalises_its_input():
    torch.manual_seed(0)
    net = SegmenterNet(pe_bands=1, width=4, depth=2, input_norm="image").eval()
    x = torch.rand(2, 3, 16, 16)
    with torch.no_grad():
        torch.testing.assert_close(net(x + 0.1), net(x), atol=1e-3, rtol=0)
        plain = SegmenterNet(pe_bands=1, width=4, depth=2).eval()
        plain.load_state_dict(net.state_dict())
        assert not torch.allclose(plain(x + 0.1), plain(x), atol=1e-3)


def test_lovasz_hinge_is_twice_one_minus_iou_at_unit_margins_and_zero_when_right():
    from selfmodel.segment.module import lovasz_hinge, segmentation_loss

    g = torch.Generator().manual_seed(0)
    truth = (torch.rand(3, 6, 5, generator=g) < 0.3).float()
    pred = (torch.rand(3, 6, 5, generator=g) < 0.3).float()
    pred[0] = truth[0]
    loss = lovasz_hinge(2 * pred - 1, truth)
    iou = [((p * t).sum() / ((p + t) > 0).sum()).item() for p, t in zip(pred, truth, strict=True)]
    assert loss.item() == pytest.approx(2 * (1 - sum(iou) / 3), abs=1e-5)
    assert lovasz_hinge(3 * (2 * truth - 1), truth).item() == 0.0  # right beyond the margin: no loss
    logits = torch.randn(3, 2, 6, 5, generator=g, requires_grad=True)
    base = segmentation_loss(logits, truth[:, None], 1.0, 1.0)
    both = segmentation_loss(logits, truth[:, None], 1.0, 1.0, lovasz_weight=0.5)
    margin = logits[:, 1] - logits[:, 0]
    assert both.item() == pytest.approx(base.item() + 0.5 * lovasz_hinge(margin, truth).item(), abs=1e-6)
    both.backward()
    assert torch.isfinite(logits.grad).all() and logits.grad.abs().sum() > 0

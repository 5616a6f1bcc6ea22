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

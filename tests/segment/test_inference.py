"""The segmenter's inference form: BatchNorm folded by hand, the same logits and masks as the trained network."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F
from torch import nn

from selfmodel.segment.evaluate import scoring_segmenter
from selfmodel.segment.inference import InferenceSegmenter, InferenceSegmenterNet, fold_batchnorm
from selfmodel.segment.learned import DEFAULT_CHECKPOINT, load_segmenter_net
from selfmodel.segment.module import SegmenterModule
from selfmodel.segment.net import SegmenterNet, logits_to_mask
from tests.segment.synthetic import synthetic_arm


def _with_statistics(net: SegmenterNet, seed: int = 0) -> SegmenterNet:
    """Non-trivial BatchNorm parameters and running statistics (a fresh network has mean 0, var 1)."""
    g = torch.Generator().manual_seed(seed)
    for m in net.modules():
        if isinstance(m, nn.BatchNorm2d):
            c = m.num_features
            m.weight.data = torch.rand(c, generator=g) + 0.5
            m.bias.data = torch.randn(c, generator=g) * 0.3
            m.running_mean = torch.randn(c, generator=g) * 0.2
            m.running_var = torch.rand(c, generator=g) + 0.3
    return net.eval()


def test_fold_batchnorm_known_answer():
    # conv: y = 2x (+ 0.1); BN: 3 (y - 0.5) / sqrt(4) + 1  ->  3x + 0.25 (+ 0.15)
    w = torch.full((1, 1, 1, 1), 2.0)
    one = torch.ones(1)
    fw, fb = fold_batchnorm(w, None, 3 * one, one, 0.5 * one, 4 * one, 0.0)
    assert fw.item() == pytest.approx(3.0) and fb.item() == pytest.approx(0.25)
    fw, fb = fold_batchnorm(w, 0.1 * one, 3 * one, one, 0.5 * one, 4 * one, 0.0)
    assert fw.item() == pytest.approx(3.0) and fb.item() == pytest.approx(0.4)


def test_fold_batchnorm_equals_conv_then_batchnorm():
    conv = nn.Conv2d(5, 7, 3, padding=2, dilation=2, bias=True)
    bn = _with_statistics(nn.Sequential(conv, nn.BatchNorm2d(7)))[1]
    x = torch.rand(2, 5, 11, 9)
    w, b = fold_batchnorm(conv.weight, conv.bias, bn.weight, bn.bias, bn.running_mean, bn.running_var, bn.eps)
    torch.testing.assert_close(F.conv2d(x, w, b, padding=2, dilation=2), bn(conv(x)), atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"pe_bands": 4, "width": 6, "depth": 3},
        {"pe_bands": 0, "width": 4, "depth": 1},
        {"pe_bands": 2, "width": 4, "depth": 4, "motion": "diff"},
        {"pe_bands": 1, "width": 5, "depth": 2, "motion": "both"},
        {"pe_bands": 4, "width": 6, "depth": 3, "input_norm": "channel"},
        {"pe_bands": 2, "width": 4, "depth": 4, "motion": "diff", "input_norm": "image"},
    ],
)
@pytest.mark.parametrize("chunk", [1, 3, None])
def test_same_logits_as_the_network(kwargs, chunk):
    net = _with_statistics(SegmenterNet(**kwargs))
    image, reference = torch.rand(5, 3, 37, 51), torch.rand(5, 3, 37, 51)
    ref = reference if net.motion != "none" else None
    with torch.no_grad():
        want = net(image, ref)
    got = InferenceSegmenterNet(net, chunk)(image, ref)
    assert got.shape == want.shape == (5, 2, 37, 51)
    torch.testing.assert_close(got, want, atol=1e-5, rtol=1e-5)


def test_the_shipped_network_within_1e_5_and_the_same_masks():
    net = load_segmenter_net(DEFAULT_CHECKPOINT)
    image, _, _ = synthetic_arm(6, size=40)
    image = torch.cat([image, torch.rand(4, 3, 40, 40)])  # the arm, and noise (logits near 0 somewhere)
    with torch.no_grad():
        want = net(image)
    got = InferenceSegmenterNet(net, chunk=4)(image)
    scale = float(want.abs().max())
    assert float((got - want).abs().max()) <= 1e-5 * max(scale, 1.0)
    assert torch.equal(logits_to_mask(got), logits_to_mask(want))
    assert torch.equal(InferenceSegmenter(net)(image), logits_to_mask(want))


def test_a_snapshot_of_the_weights():
    net = _with_statistics(SegmenterNet(pe_bands=1, width=4, depth=2))
    fast = InferenceSegmenterNet(net)
    x = torch.rand(2, 3, 16, 16)
    before = fast(x)
    with torch.no_grad():
        for p in net.parameters():
            p.add_(1.0)
    assert torch.equal(fast(x), before)


def test_bad_inputs_fail_clearly():
    net = SegmenterNet(pe_bands=1, width=4, depth=2, motion="diff").eval()
    with pytest.raises(ValueError, match="chunk must be >= 1"):
        InferenceSegmenterNet(net, chunk=0)
    fast = InferenceSegmenterNet(net)
    with pytest.raises(ValueError, match="pass a reference frame"):
        fast(torch.rand(1, 3, 8, 8))
    with pytest.raises(ValueError, match="expected an image of shape"):
        fast(torch.rand(1, 4, 8, 8))
    with pytest.raises(ValueError, match="must match image"):
        fast(torch.rand(1, 3, 8, 8), torch.rand(1, 3, 8, 4))
    assert InferenceSegmenter(net).uses_reference


def test_scoring_segmenter_follows_the_config():
    module = SegmenterModule(pe_bands=1, width=4, depth=2)
    assert isinstance(scoring_segmenter(module, {}), InferenceSegmenter)
    assert scoring_segmenter(module, {"fold_batchnorm": False}) is module
    assert scoring_segmenter(module, {"net_batch": None}).net.chunk is None
    plain = nn.Identity()
    assert scoring_segmenter(plain, {}) is plain  # not a segmenter network: scored as it is
    with pytest.raises(ValueError, match="model.evaluation.fold_batchnorm must be true or false"):
        scoring_segmenter(module, {"fold_batchnorm": "yes"})
    with pytest.raises(ValueError, match="model.evaluation.net_batch must be an integer >= 1"):
        scoring_segmenter(module, {"net_batch": 0})

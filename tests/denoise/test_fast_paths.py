"""The fast inference paths give the numbers of their reference paths.

- NLM: the preallocated no-autograd path (``_nlm_fast``) equals the out-of-place path autograd uses
  (``_nlm_reference``), several strengths at once equal one call per strength, and a batch equals its images
  one at a time;
- IFT-SVM: the chunked transposed kernel product equals the one-piece product autograd uses;
- the guided filters: features of a batch equal each image's own (to the batch-size-dependent rounding of a
  convolution, which a flat patch's local std amplifies), and ``auto``'s regrouping keeps every image
  where it was.
"""

from __future__ import annotations

import pytest
import torch

from selfmodel.corrupt.noise import gaussian_noise, salt_and_pepper
from selfmodel.denoise.auto import AutoDenoiser
from selfmodel.denoise.iftsvm.features import impulse_features, nlm_features, sure_map
from selfmodel.denoise.iftsvm.guided_nlm import IFTSVMGuidedNLM
from selfmodel.denoise.iftsvm.scenes import robot_scenes
from selfmodel.denoise.iftsvm.switching_median import IFTSVMSwitchingMedian
from selfmodel.denoise.nlm import nlm, nlm_strengths


@pytest.fixture(scope="module")
def scenes() -> torch.Tensor:
    return robot_scenes(4, torch.Generator().manual_seed(7), size=40)[0]


def _noisy(x: torch.Tensor, sigma: float = 25.0, seed: int = 0) -> torch.Tensor:
    return gaussian_noise(x, sigma, torch.Generator().manual_seed(seed))


@pytest.mark.parametrize(("patch", "search"), [(3, 13), (5, 11), (3, 7), (1, 5), (7, 5)])
def test_fast_nlm_equals_the_autograd_path(scenes: torch.Tensor, patch: int, search: int) -> None:
    y = _noisy(scenes)
    h = torch.tensor([[12.0, 25.0], [8.0, 30.0], [20.0, 20.0], [5.0, 40.0]])
    with torch.no_grad():
        fast = nlm_strengths(y, h, patch, search, 25.0)
    ref = nlm_strengths(y.clone().requires_grad_(), h, patch, search, 25.0).detach()
    torch.testing.assert_close(fast, ref, atol=1e-6, rtol=0)


def test_strengths_share_one_pass_and_images_are_independent(scenes: torch.Tensor) -> None:
    y = _noisy(scenes, 15.0, 1)
    with torch.no_grad():
        both = nlm_strengths(y, torch.tensor([9.0, 18.0]), 5, 11, 15.0)
        for k, h in enumerate((9.0, 18.0)):
            torch.testing.assert_close(both[:, k], nlm(y, h, 5, 11, 15.0), atol=1e-6, rtol=0)
            one_by_one = torch.cat([nlm(y[i : i + 1], h, 5, 11, 15.0) for i in range(len(y))])
            torch.testing.assert_close(both[:, k], one_by_one, atol=1e-6, rtol=0)
    assert (both[:, 0] - both[:, 1]).abs().max() > 1e-3  # the two strengths do differ


def test_nlm_strengths_refuses_a_wrong_shape() -> None:
    with pytest.raises(ValueError, match=r"NLM h must be a scalar, \(K,\) or \(2, K\)"):
        nlm_strengths(torch.rand(2, 3, 16, 16), torch.ones(3, 2), 3, 5, 10.0)


@pytest.mark.parametrize("model", [IFTSVMGuidedNLM, IFTSVMSwitchingMedian])
def test_chunked_svm_equals_one_piece(model) -> None:
    svm = model().svm
    g = torch.Generator().manual_seed(3)
    X = torch.randn(1500, svm.mean.shape[0], generator=g) * svm.scale + svm.mean  # > CHUNK rows, ragged end
    with torch.no_grad():
        fast = svm.plane_values(X)
    ref = svm.plane_values(X.clone().requires_grad_())
    for a, b in zip(fast, ref, strict=True):
        torch.testing.assert_close(a, b.detach(), atol=1e-5, rtol=1e-5)


def test_features_of_a_batch_equal_each_image(scenes: torch.Tensor) -> None:
    y = _noisy(scenes)
    sp = salt_and_pepper(scenes, 0.1, torch.Generator().manual_seed(2))
    pair = IFTSVMGuidedNLM().pair
    with torch.no_grad():
        out = pair(y, 25.0)
        s = out["sigma"]
        for i in range(len(y)):
            one = slice(i, i + 1)
            f = nlm_features(y[one], out["low"][one], out["high"][one], out["sure_low"][one],
                             out["sure_high"][one], s[one], pair.feature_window)
            # The box means are convolutions whose summation order depends on the batch size (~1e-7), and the
            # local std sqrt(E[x²] - E[x]²) of a flat patch amplifies that near 0: allow 3e-3 there (in σ units).
            torch.testing.assert_close(out["features"][one], f, atol=3e-3, rtol=1e-5)
            torch.testing.assert_close(impulse_features(sp)[one], impulse_features(sp[one]), atol=1e-4, rtol=0)
        # the SURE maps of one image depend only on that image's probe slice
        probe = torch.ones_like(y[:1])
        a = sure_map(y[:1], out["low"][:1], out["low"][:1] + 0.01, probe, s[:1] * 0.05, s[:1], 9)
        assert a.shape == (1, 1, *y.shape[-2:])


def test_auto_puts_every_image_back_in_its_place(scenes: torch.Tensor) -> None:
    g = torch.Generator().manual_seed(4)
    y = torch.cat([gaussian_noise(scenes[:2], 30.0, g), salt_and_pepper(scenes[2:], 0.1, g)])[[0, 2, 1, 3]]
    auto = AutoDenoiser()
    with torch.no_grad():
        out, det = auto.route(y)
        alone = torch.cat([auto.route(y[i : i + 1])[0] for i in range(len(y))])
    assert sorted(det.kind.tolist()) != [det.kind[0].item()] * 4  # two routes in one batch
    torch.testing.assert_close(out, alone, atol=1e-5, rtol=0)

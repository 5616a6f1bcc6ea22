"""The generic operations now come from kornia: the numbers are those of the project's own code before it.

Each reference below is the code the library had before the move (torch only), kept here so that the test can
fail: Gaussian taps, the separable reflect blur, the Wiener PSF, clutter's replicate blur, the box mean, the Sobel
and central-difference gradients. Also: the shipped IFT-SVM files still load, and a tuned file written before
``AutoDenoiser`` moved (``detect.py``, attribute ``median``) loads into today's (``auto.py``, ``sp_filter``).
"""

from __future__ import annotations

import io
import math

import pytest
import torch
import torch.nn.functional as F

from selfmodel.background.clutter import finish
from selfmodel.base.checks import check_image, check_in_range, check_nonnegative, check_odd
from selfmodel.corrupt.noise import default_kernel_size, gaussian_blur, gaussian_kernel1d
from selfmodel.denoise.auto import AutoDenoiser
from selfmodel.denoise.estimate import _gradient_magnitude
from selfmodel.denoise.iftsvm.features import box_filter, gradient_magnitude
from selfmodel.denoise.iftsvm.guided_nlm import DEFAULT_FILE as NLM_FILE
from selfmodel.denoise.iftsvm.guided_nlm import MODEL_NAME as NLM_MODEL
from selfmodel.denoise.iftsvm.guided_nlm import IFTSVMGuidedNLM
from selfmodel.denoise.iftsvm.svm import WEIGHTS_DIR, read_fitted
from selfmodel.denoise.iftsvm.switching_median import DEFAULT_FILE as MEDIAN_FILE
from selfmodel.denoise.iftsvm.switching_median import MODEL_NAME as MEDIAN_MODEL
from selfmodel.denoise.iftsvm.switching_median import IFTSVMSwitchingMedian
from selfmodel.denoise.median import Median
from selfmodel.denoise.tune.loss import boundary_weights
from selfmodel.denoise.tuned_file import load_tuned, read_tuned, save_tuned
from selfmodel.denoise.wiener import gaussian_psf
from selfmodel.metrics.image import boundary_f1, mask_boundary


def _old_taps(sigma: float, k: int) -> torch.Tensor:
    i = torch.arange(-(k // 2), k // 2 + 1, dtype=torch.float32)
    g = torch.exp(-(i**2) / (2.0 * torch.tensor(sigma).clamp_min(1e-6) ** 2))
    return g / g.sum()


def _old_blur(x: torch.Tensor, sigma: float) -> torch.Tensor:
    B, C, H, W = x.shape
    k = default_kernel_size(sigma)
    g, half = _old_taps(sigma, k), k // 2
    y = F.pad(x.reshape(B * C, 1, H, W), (half,) * 4, mode="reflect")
    y = F.conv2d(F.conv2d(y, g.view(1, 1, 1, k)), g.view(1, 1, k, 1))
    return y.reshape(B, C, H, W)


@pytest.mark.parametrize("sigma", [0.3, 0.8, 1.5, 2.0, 3.0])
def test_gaussian_taps_and_blur_are_bit_identical(sigma):
    k = default_kernel_size(sigma)
    assert torch.equal(gaussian_kernel1d(sigma, k), _old_taps(sigma, k))
    x = torch.rand(3, 3, 40, 37, generator=torch.Generator().manual_seed(0))
    assert torch.equal(gaussian_blur(x, sigma), _old_blur(x, sigma))
    assert torch.equal(gaussian_kernel1d(0.0, 5), torch.tensor([0.0, 0.0, 1.0, 0.0, 0.0]))


def test_wiener_psf_is_the_outer_product_of_the_taps_and_keeps_its_gradient():
    for s in (0.7, 1.9):
        k = default_kernel_size(s)
        g = _old_taps(s, k)
        assert torch.equal(gaussian_psf(s)[0, 0], g[:, None] * g[None, :])
    s = torch.tensor([1.0, 2.5], requires_grad=True)
    psf = gaussian_psf(s)
    assert psf.shape == (2, 1, 17, 17) and torch.allclose(psf.sum((-2, -1)), torch.ones(2, 1))
    (psf[:, 0, 8, 8].sum()).backward()
    assert (s.grad < 0).all()  # a wider PSF has a lower peak


def test_clutter_depth_of_field_blur_is_bit_identical():
    def old(g: torch.Generator, img: torch.Tensor) -> torch.Tensor:  # the former clutter.finish, blur always on
        img = img.clamp(0, 1)
        gamma = float(torch.exp(torch.rand(1, generator=g) * 0.8 - 0.4))
        img = img.pow(gamma) * float(0.7 + torch.rand(1, generator=g) * 0.45)
        torch.rand(1, generator=g)
        sigma = float(0.5 + torch.rand(1, generator=g) * 1.0)
        k = torch.exp(-((torch.arange(-3, 4, dtype=torch.float32)) ** 2) / (2 * sigma**2))
        k = (k / k.sum()).view(1, 1, 1, -1)
        x = img.unsqueeze(1)
        x = F.conv2d(F.pad(x, (3, 3, 0, 0), mode="replicate"), k)
        x = F.conv2d(F.pad(x, (0, 0, 3, 3), mode="replicate"), k.transpose(2, 3))
        return x.squeeze(1).clamp(0, 1)

    img = torch.rand(3, 30, 44, generator=torch.Generator().manual_seed(4))
    for seed in range(5):
        new = finish(torch.Generator().manual_seed(seed), img, blur_prob=1.0)
        assert torch.equal(new, old(torch.Generator().manual_seed(seed), img)), seed


def test_feature_box_mean_and_gradients_match_the_former_code():
    x = torch.rand(2, 3, 33, 29, generator=torch.Generator().manual_seed(1))
    for size in (3, 5, 9):
        r = size // 2
        ref = F.avg_pool2d(F.pad(x, (r,) * 4, mode="reflect"), size, stride=1)
        torch.testing.assert_close(box_filter(x, size), ref, atol=1e-6, rtol=0)  # a conv vs a pool: rounding only
    sobel = torch.tensor([[-1.0, 0.0, 1.0], [-2.0, 0.0, 2.0], [-1.0, 0.0, 1.0]]) / 8
    xp = F.pad(x, (1,) * 4, mode="reflect")
    gx = F.conv2d(xp, sobel.expand(3, 1, 3, 3), groups=3)
    gy = F.conv2d(xp, sobel.T.expand(3, 1, 3, 3), groups=3)
    assert torch.equal(gradient_magnitude(x), (gx * gx + gy * gy).add(1e-12).sqrt())
    g = x[:, :1]
    gp = F.pad(g, (1,) * 4, mode="replicate")
    dx, dy = (gp[..., 1:-1, 2:] - gp[..., 1:-1, :-2]) / 2, (gp[..., 2:, 1:-1] - gp[..., :-2, 1:-1]) / 2
    ref = torch.sqrt(dx**2 + dy**2)
    assert torch.equal(_gradient_magnitude(g), ref)


def test_checks_raise_one_line_naming_the_key():
    assert check_odd("denoise.patch_size", 5) == 5 and check_odd("k", 3.0) == 3
    for bad in (4, 0, -3, True, 2.5, "x", None):
        with pytest.raises(ValueError, match=r"^denoise.patch_size must be an odd integer >= 1, got") as e:
            check_odd("denoise.patch_size", bad)
        assert "\n" not in str(e.value)
    with pytest.raises(ValueError, match=r"expected an image batch of shape \(B, C, H, W\), got \(3, 8, 8\)"):
        check_image(torch.rand(3, 8, 8))
    with pytest.raises(ValueError, match="floating"):
        check_image(torch.zeros(1, 3, 8, 8, dtype=torch.uint8))
    assert check_nonnegative("noise.sigma", 2) == 2.0
    with pytest.raises(ValueError, match=r"noise.sigma must be a finite number >= 0, got nan"):
        check_nonnegative("noise.sigma", math.nan)
    with pytest.raises(ValueError, match=r"noise.p must be in \[0, 1\], got 1.5"):
        check_in_range("noise.p", 1.5, 0.0, 1.0)


def test_the_shipped_iftsvm_files_load_with_their_keys():
    for cls, file, name in ((IFTSVMGuidedNLM, NLM_FILE, NLM_MODEL), (IFTSVMSwitchingMedian, MEDIAN_FILE, MEDIAN_MODEL)):
        assert (WEIGHTS_DIR / file).is_file()
        _, state = read_fitted("default", name, file)
        module = cls()
        assert module.svm.fitted
        assert set(module.state_dict()) == set(state)
        for k, v in module.state_dict().items():
            if isinstance(v, torch.Tensor):
                assert torch.equal(v, state[k].to(v.dtype)), k


def test_a_tuned_auto_file_from_before_the_move_loads(tmp_path):
    auto = AutoDenoiser(sp=Median(3, blend=0.6))
    new = tmp_path / "new.pt"
    save_tuned(new, auto)
    payload = torch.load(new, weights_only=True)
    assert payload["class"] == "selfmodel.denoise.auto.AutoDenoiser" and "sp_filter.blend" in payload["state"]
    # the same file as the former detect.AutoDenoiser wrote it: its sp filter was the attribute ``median``
    old = dict(payload, **{"class": "selfmodel.denoise.detect.AutoDenoiser"})
    old["state"] = {k.replace("sp_filter.", "median."): v for k, v in payload["state"].items()}
    old["settings"] = {("median" if k == "sp_filter" else k): v for k, v in payload["settings"].items()}
    buf = io.BytesIO()
    torch.save(old, buf)
    (tmp_path / "old.pt").write_bytes(buf.getvalue())
    assert read_tuned(tmp_path / "old.pt")["class"] == "selfmodel.denoise.auto.AutoDenoiser"
    fresh = load_tuned(tmp_path / "old.pt", AutoDenoiser(sp=Median(3)))
    assert float(fresh.sp_filter.blend.detach()) == pytest.approx(0.6)
    with pytest.raises(ValueError, match="kernel_size 3 in the file, 5 here"):
        load_tuned(tmp_path / "old.pt", AutoDenoiser(sp=Median(5)))


def test_kornia_dilation_gives_the_former_max_pool_neighbourhoods():
    m = (torch.rand(4, 1, 40, 40, generator=torch.Generator().manual_seed(2)) > 0.6).float()
    b = mask_boundary(m).float()
    for width in (1, 2, 3):
        ref = 1.0 + 4.0 * F.max_pool2d(b, 2 * width + 1, stride=1, padding=width)
        assert torch.equal(boundary_weights(m, width), ref)
    p = (torch.rand(4, 1, 40, 40, generator=torch.Generator().manual_seed(3)) > 0.6).float()
    bp, bg = mask_boundary(p).float(), b
    near_g, near_p = F.max_pool2d(bg, 5, stride=1, padding=2), F.max_pool2d(bp, 5, stride=1, padding=2)
    prec = (bp * near_g).flatten(1).sum(1) / bp.flatten(1).sum(1)
    rec = (bg * near_p).flatten(1).sum(1) / bg.flatten(1).sum(1)
    assert torch.equal(boundary_f1(p, m, 2), 2 * prec * rec / (prec + rec))

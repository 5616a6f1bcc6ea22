import math

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from skimage.restoration import wiener as sk_wiener

from selfmodel.corrupt.noise import gaussian_blur, gaussian_kernel2d, gaussian_noise, salt_and_pepper
from selfmodel.denoise import NLM, Median, Wiener, median_filter, wiener_deconvolve
from selfmodel.denoise.estimate import (
    _REBLUR,
    BLUR_CALIBRATION,
    _blur_matrix,
    _calibrate,
    _max3,
    _row_quantile,
    blur_calibration,
    estimate_blur_sigma,
    estimate_noise_sigma,
    impulse_fraction,
)
from selfmodel.denoise.nlm import clipped_mean, declip_mean, nlm
from selfmodel.metrics.image import psnr
from tests.denoise._images import robot_like


def test_wiener_undoes_known_psf():
    x, _ = robot_like(2, clutter=True, seed=1)
    x = x.double()
    y = gaussian_blur(x, 1.0)
    out = wiener_deconvolve(y, gaussian_kernel2d(1.0, dtype=torch.float64), 1e-9)
    assert psnr(out, x).min() > 60 and psnr(y, x).max() < 30


def test_wiener_matches_skimage_periodic_laplacian():
    x = torch.rand(1, 1, 24, 28, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    psf = gaussian_kernel2d(1.2, 7, torch.float64)
    ours = wiener_deconvolve(x, psf, 0.01, reg="laplacian", boundary="periodic", clip=False).clamp(-1, 1)
    ref = sk_wiener(x[0, 0].numpy(), psf.numpy(), 0.01)
    assert abs(ours[0, 0].numpy() - ref).max() < 1e-10


def _mirrored_fft_wiener(x: np.ndarray, psf: np.ndarray, k: float, reg: str) -> np.ndarray:
    """The symmetric-boundary Wiener written out in numpy: mirror to (2H-2, 2W-2), FFT, filter, crop."""
    H, W = x.shape[-2:]
    xp = np.concatenate([x, x[..., :, -2:0:-1]], axis=-1)
    xp = np.concatenate([xp, xp[..., -2:0:-1, :]], axis=-2)

    def otf(kern: np.ndarray) -> np.ndarray:
        big = np.zeros(xp.shape[-2:])
        big[: kern.shape[0], : kern.shape[1]] = kern
        return np.fft.fft2(np.roll(big, (-(kern.shape[0] // 2), -(kern.shape[1] // 2)), axis=(0, 1)))

    Hf = otf(psf)
    lap = np.array([[0, -1, 0], [-1, 4, -1], [0, -1, 0]], dtype=float)
    filt = np.conj(Hf) / (np.abs(Hf) ** 2 + k * (np.abs(otf(lap)) ** 2 if reg == "laplacian" else 1.0))
    if reg == "none":
        filt = filt / (filt[0, 0] * Hf[0, 0]).real
    return np.fft.ifft2(filt * np.fft.fft2(xp)).real[..., :H, :W]


@pytest.mark.parametrize("reg", ["none", "laplacian"])
@pytest.mark.parametrize("symmetric", [True, False])
def test_symmetric_wiener_is_the_mirrored_fft(reg, symmetric):
    # A PSF symmetric in each axis takes the DCT-I path, any other the FFT of the mirror: both are the formula.
    x = torch.rand(2, 3, 20, 27, dtype=torch.float64, generator=torch.Generator().manual_seed(1))
    psf = gaussian_kernel2d(1.3, 9, torch.float64)
    if not symmetric:
        psf = torch.roll(psf, 1, dims=1)
    ours = wiener_deconvolve(x, psf, 0.01, reg=reg, clip=False).numpy()
    ref = _mirrored_fft_wiener(x.numpy(), psf.numpy(), 0.01, reg)
    assert abs(ours - ref).max() < 1e-10


def test_blind_wiener_estimates_sigma():
    x, _ = robot_like(2, clutter=False, seed=2)
    raw = estimate_blur_sigma(gaussian_blur(x, 2.0), calibrated=False)  # the step-edge model alone
    assert ((raw > 1.3) & (raw < 2.4)).all()
    est = estimate_blur_sigma(gaussian_blur(x, 2.0))  # calibrated for the arm's thin links: reads higher
    assert (est > raw).all() and ((est > 1.5) & (est < 2.7)).all()
    assert (estimate_blur_sigma(x) < 0.4).all()
    y = gaussian_blur(x, 2.0)
    assert (psnr(Wiener()(y), x) > psnr(y, x) + 2).all()


def test_batched_blur_estimate_parts_match_their_definitions():
    g = torch.Generator().manual_seed(2)
    x = torch.rand(3, 1, 17, 23, generator=g)
    m = _blur_matrix(17, _REBLUR, torch.float32) @ x @ _blur_matrix(23, _REBLUR, torch.float32).T
    assert torch.allclose(m, gaussian_blur(x, _REBLUR), atol=1e-6)
    assert torch.equal(_max3(x), F.max_pool2d(x, 3, stride=1, padding=1))
    v = torch.rand(4, 200, generator=g)
    valid = torch.rand(4, 200, generator=g) < torch.tensor([[0.5], [0.05], [0.005], [0.0]])
    for q in (0.7, 0.995):
        got = _row_quantile(v, valid, q)
        for b in range(4):
            want = torch.quantile(v[b][valid[b]], q) if valid[b].any() else torch.tensor(float("nan"))
            assert torch.allclose(got[b], want, equal_nan=True, atol=1e-6), (q, b)


def test_blur_calibration_is_monotone_and_measured_by_its_function():
    raw, true = (torch.tensor(v) for v in BLUR_CALIBRATION)
    assert (raw.diff() > 0).all() and (true.diff() > 0).all() and (true[raw <= 0.15] == raw[raw <= 0.15]).all()
    r = torch.linspace(0, 4, 81)
    c = _calibrate(r)
    assert (c.diff() > 0).all() and torch.allclose(_calibrate(raw), true, atol=1e-6)
    # blur_calibration re-measures the table's first column on any images: a step edge reads its own sigma.
    step = torch.zeros(1, 3, 48, 48)
    step[..., 24:] = 1.0
    step = torch.cat([step, step.transpose(-1, -2)])
    got = blur_calibration(step, (1.0, 2.0, 3.0))
    assert torch.allclose(got, torch.tensor([1.0, 2.0, 3.0]), atol=0.25)


def test_median_exact_and_removes_isolated_impulses():
    g = torch.Generator().manual_seed(0)
    x = torch.rand(2, 3, 15, 17, generator=g)
    for k in (3, 5, 7, 9):
        r = k // 2
        p = F.pad(x, (r, r, r, r), mode="reflect")
        ref = F.unfold(p.reshape(6, 1, 15 + 2 * r, 17 + 2 * r), k).median(1).values.reshape(x.shape)
        assert torch.equal(median_filter(x, k), ref)
    flat = torch.full((1, 3, 20, 20), 0.4)
    noisy = flat.clone()
    noisy[..., 3, 5] = 1.0
    noisy[..., 10, 12] = 0.0
    noisy[..., 0, 0] = 1.0  # a corner impulse: the reflect border does not copy it into its own window
    assert torch.equal(median_filter(noisy, 3), flat)
    assert torch.equal(Median(3)(noisy), flat)  # blend 1 is the plain median exactly


def test_nlm_strength_follows_sigma():
    m = NLM(h_factor=0.7, h_power=0.3)
    s = torch.tensor([10.0, 25.0, 50.0])
    h = m.strength(s).detach()
    assert h[1] == pytest.approx(17.5) and (h.diff() > 0).all() and ((h / s).diff() < 0).all()
    assert torch.allclose(NLM(h_power=0.0).strength(s).detach(), 0.7 * s)


def test_nlm_lowers_error_at_sigma_25():
    x, _ = robot_like(2, clutter=True, seed=3)
    y = gaussian_noise(x, 25.0, torch.Generator().manual_seed(0))
    assert (psnr(nlm(y, 15.0, 5, 11, 25.0), x) > psnr(y, x) + 4).all()
    est = estimate_noise_sigma(y)
    assert ((est > 22) & (est < 28)).all()
    assert (psnr(NLM()(y), x) > psnr(y, x) + 4).all()


def test_clipped_mean_is_the_mean_of_clipped_gaussians_and_declip_inverts_it():
    mu = torch.tensor([0.0, 0.01, 0.05, 0.3, 0.5, 0.8, 0.97, 1.0], dtype=torch.float64)
    n = torch.randn(400_000, 1, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    for s in (4 / 255, 25 / 255, 60 / 255):
        mc = (mu + s * n).clamp(0, 1).mean(dim=0)  # Monte Carlo, standard error < 1e-4
        assert torch.allclose(clipped_mean(mu, s), mc, atol=5e-4), s
        grid = torch.linspace(0, 1, 1001)
        assert torch.allclose(declip_mean(clipped_mean(grid, s), s), grid, atol=1e-5), s
        # beyond the range of clipped means: the bounds
        assert torch.allclose(declip_mean(torch.tensor([0.0, 1.0]), s), torch.tensor([0.0, 1.0]), atol=1e-6)
    assert torch.equal(declip_mean(grid, 0.0), grid)
    # the gradient is 1 / P(not clipped): 1 far from the bounds, 1 / (1 - Φ(-0.4)) at 0.4σ below 1
    m = clipped_mean(torch.tensor([0.5, 0.98]), 0.05).requires_grad_()
    declip_mean(m, 0.05).sum().backward()
    assert torch.allclose(m.grad, torch.tensor([1.0, 1 / (1 - 0.5 * math.erfc(0.4 / math.sqrt(2)))]), atol=1e-3)


def test_nlm_removes_the_clipping_bias_on_a_white_wall():
    # clip(1 + n) averages to 1 - σ/√(2π) (4 grey levels at σ = 10). Declipped, what is left is the estimate's
    # own spread below a value on the bound (it cannot go above 1).
    x = torch.ones(2, 3, 48, 48)
    y = gaussian_noise(x, 10.0, torch.Generator().manual_seed(0))
    with torch.no_grad():
        plain, declipped = NLM(sigma=10.0, declip=False)(y), NLM(sigma=10.0)(y)
    assert (plain - x).mean() * 255 == pytest.approx(-10 / (2 * torch.pi) ** 0.5, abs=0.3)
    assert abs(float((declipped - x).mean()) * 255) < 0.6
    assert (psnr(declipped, x) > psnr(plain, x) + 6).all()


def test_impulse_fraction_estimates_p():
    x, _ = robot_like(2, clutter=True, seed=4)
    p = impulse_fraction(salt_and_pepper(x, 0.1, torch.Generator().manual_seed(0)))
    assert ((p > 0.08) & (p < 0.12)).all()
    assert (impulse_fraction(x) < 0.002).all()


def test_gradients_reach_every_tunable_parameter():
    x, _ = robot_like(1, clutter=True, seed=5, size=32)
    x = x.requires_grad_()
    for m, y in (
        (Wiener(sigma=1.5), gaussian_blur(x, 1.5)),
        (Wiener(), gaussian_blur(x, 1.5)),
        (Median(3, blend=0.7), salt_and_pepper(x, 0.1, torch.Generator().manual_seed(0))),
        (NLM(sigma=20.0, search_size=7), gaussian_noise(x, 20.0, torch.Generator().manual_seed(0))),
    ):
        x.grad = None
        m(y).square().mean().backward()
        for name, p in m.named_parameters():
            assert p.grad is not None and p.grad.abs() > 0, (type(m).__name__, name)
        assert x.grad is not None and x.grad.abs().sum() > 0


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda: Median(4), "median kernel_size must be an odd integer >= 1, got 4"),
        (lambda: Median(3, blend=1.5), r"denoise.blend must be in \[0, 1\]"),
        (lambda: Wiener(sigma=-1.0), "denoise.sigma must be > 0 or null"),
        (lambda: Wiener(k=0.0), "denoise.k must be > 0"),
        (lambda: Wiener(reg="tv"), "denoise.reg must be one of"),
        (lambda: NLM(patch_size=4), "denoise.patch_size must be an odd integer"),
        (lambda: NLM(h_factor=-1), "denoise.h_factor must be > 0"),
        (lambda: NLM(h_power=2.0), r"denoise.h_power must be in \[0, 1\], got 2.0"),
        (lambda: nlm(torch.rand(1, 3, 16, 16), -3.0), "NLM h must be finite and >= 0"),
    ],
)
def test_invalid_filter_parameters(make, match):
    with pytest.raises(ValueError, match=match) as e:
        make()
    assert "\n" not in str(e.value)

"""Wiener deconvolution in the frequency domain (torch.fft), differentiable in the input, the PSF and K.

``X̂ = H* / (|H|² + K |Λ|²) · Y`` with H the PSF's transfer function and Λ either 1 (the paper's constant
noise-to-signal ratio S_n/S_i = K) or the discrete Laplacian (scikit-image's ``restoration.wiener`` default).
An FFT treats the image as periodic: without care the borders ring. The default ``boundary="symmetric"``
mirrors the image into a (2H - 2) × (2W - 2) periodic image that is continuous everywhere: nothing rings.
The DFT of that mirrored image is the DCT-I of the original, and with a PSF symmetric in each axis (every
Gaussian) the filter is real and even too, so the whole deconvolution is ``D_H (F ⊙ (C_H X C_Wᵀ)) D_Wᵀ``:
four small matrix products per channel on the H × W image instead of FFTs of one four times its size (the
same numbers; the FFT of the mirror remains for asymmetric PSFs).
"""

from __future__ import annotations

import functools
import math

import torch
import torch.nn.functional as F
from kornia.filters import get_gaussian_kernel2d
from torch import nn

from selfmodel.base.checks import check_image, check_odd
from selfmodel.corrupt.noise import default_kernel_size
from selfmodel.denoise.estimate import estimate_blur_sigma
from selfmodel.denoise.tuned_file import load_tuned

_BOUNDARIES = ("symmetric", "reflect", "periodic")
_REGS = ("none", "laplacian")


def gaussian_psf(sigma: torch.Tensor | float, kernel_size: int | None = None) -> torch.Tensor:
    """Normalised Gaussian PSFs (kornia's ``get_gaussian_kernel2d``), differentiable in sigma.

    Args:
        sigma: scalar or (B,) standard deviations in pixels (> 0).
        kernel_size: odd side; default ``2 * ceil(3 * max sigma) + 1``.

    Returns:
        (B, 1, k, k) PSFs each summing to 1 (B = 1 for a scalar sigma).
    """
    s = torch.as_tensor(sigma, dtype=torch.float32).reshape(-1)
    if (s.detach() <= 0).any() or not torch.isfinite(s.detach()).all():
        raise ValueError(f"PSF sigma must be finite and > 0, got {s.detach().tolist()}")
    k = default_kernel_size(float(s.detach().max())) if kernel_size is None else check_odd("kernel_size", kernel_size)
    return get_gaussian_kernel2d(k, torch.stack([s, s], dim=-1)).unsqueeze(1)


def _transfer(kernel: torch.Tensor, shape: tuple[int, int]) -> torch.Tensor:
    """rfft2 of a (N, 1, kh, kw) kernel zero-padded to ``shape`` with its centre moved to the origin."""
    kh, kw = kernel.shape[-2:]
    H, W = shape
    if kh > H or kw > W:
        raise ValueError(f"PSF of size {(kh, kw)} larger than the (padded) image {(H, W)}")
    padded = F.pad(kernel, (0, W - kw, 0, H - kh))
    padded = torch.roll(padded, shifts=(-(kh // 2), -(kw // 2)), dims=(-2, -1))
    return torch.fft.rfft2(padded)


@functools.lru_cache(maxsize=16)
def _dct1(n: int, dtype: torch.dtype, device: str) -> tuple[torch.Tensor, torch.Tensor]:
    """(forward, inverse) (n, n) DCT-I matrices: the DFT of the whole-sample mirror of length 2n - 2.

    forward[u, m] = c_m cos(π u m / (n - 1)) with c = 1 at both ends and 2 inside (the mirror counts the inner
    samples twice); inverse[m, u] = c_u cos(π u m / (n - 1)) / (2n - 2)."""
    i = torch.arange(n, dtype=torch.float64)
    cos = torch.cos(math.pi * i[:, None] * i[None, :] / (n - 1))
    c = torch.full((n,), 2.0, dtype=torch.float64)
    c[0] = c[-1] = 1.0
    fwd, inv = cos * c[None, :], cos * c[None, :] / (2 * n - 2)  # cos is symmetric: inv[m, u] = c_u cos(...)
    return fwd.to(dtype=dtype, device=device), inv.to(dtype=dtype, device=device)


def _even_transfer(kernel: torch.Tensor, shape: tuple[int, int]) -> torch.Tensor:
    """DCT-I-domain transfer (N, 1, H, W) of (N, 1, kh, kw) kernels symmetric in each axis: the (real) DFT of
    each kernel centred in the (2H - 2) × (2W - 2) mirror, Σ k[i, j] cos(π u i / (H - 1)) cos(π v j / (W - 1)),
    as two small matrix products."""
    kh, kw = kernel.shape[-2:]
    H, W = shape
    if kh > 2 * H - 2 or kw > 2 * W - 2:
        raise ValueError(f"PSF of size {(kh, kw)} larger than the (padded) image {(2 * H - 2, 2 * W - 2)}")

    def basis(n: int, k: int) -> torch.Tensor:
        u = torch.arange(n, dtype=torch.float64)
        i = torch.arange(k, dtype=torch.float64) - k // 2
        return torch.cos(math.pi * u[:, None] * i[None, :] / (n - 1)).to(kernel)

    return basis(H, kh) @ kernel @ basis(W, kw).T


def _symmetric(kernel: torch.Tensor) -> bool:
    k = kernel.detach()
    return bool(torch.equal(k, k.flip(-1)) and torch.equal(k, k.flip(-2)))


def _laplacian(dtype: torch.dtype, device) -> torch.Tensor:
    lap = torch.zeros(1, 1, 3, 3, dtype=dtype, device=device)
    lap[..., 1, 1] = 4.0
    lap[..., 0, 1] = lap[..., 2, 1] = lap[..., 1, 0] = lap[..., 1, 2] = -1.0
    return lap


def wiener_deconvolve(
    x: torch.Tensor,
    psf: torch.Tensor,
    k: torch.Tensor | float,
    reg: str = "none",
    boundary: str = "symmetric",
    clip: bool = True,
) -> torch.Tensor:
    """Wiener deconvolution ``H* / (|H|² + K |Λ|²)`` of each channel.

    Args:
        x: (B, C, H, W) blurred image in [0, 1].
        psf: (kh, kw) one PSF for all, or (B, 1, kh, kw) one per image (odd sides, centred).
        k: noise-to-signal ratio K > 0 (S_n / S_i), scalar or (B,) tensor; differentiable.
        reg: "none" (Λ = 1, the paper's formula, rescaled to unit gain at DC) or "laplacian" (scikit-image's
            default regulariser, which is 0 at DC).
        boundary: "symmetric" (mirror to (2H-2) × (2W-2), no ringing), "reflect" (reflect-pad by the PSF
            size) or "periodic" (plain FFT, identical to ``skimage.restoration.wiener``).
        clip: clamp the result to [0, 1].

    Returns:
        (B, C, H, W) restored image.
    """
    check_image(x)
    if reg not in _REGS:
        raise ValueError(f"reg must be one of {list(_REGS)}, got {reg!r}")
    if boundary not in _BOUNDARIES:
        raise ValueError(f"boundary must be one of {list(_BOUNDARIES)}, got {boundary!r}")
    if psf.ndim == 2:
        psf = psf[None, None]
    if psf.ndim != 4 or psf.shape[1] != 1 or psf.shape[0] not in (1, x.shape[0]):
        raise ValueError(f"psf must be (kh, kw) or ({x.shape[0]}, 1, kh, kw), got {tuple(psf.shape)}")
    k_t = torch.as_tensor(k, dtype=x.dtype, device=x.device)
    if (k_t.detach() <= 0).any():
        raise ValueError(f"Wiener K must be > 0, got {k_t.detach().tolist()}")
    k_t = k_t.reshape(-1, 1, 1, 1) if k_t.ndim else k_t
    B, C, H, W = x.shape
    psf = psf.to(x.dtype)
    if boundary == "symmetric" and H > 2 and W > 2 and _symmetric(psf):
        return _wiener_even(x, psf, k_t, reg, clip)
    if boundary == "symmetric":
        # Whole-sample mirror (period 2H - 2), the periodic form of the reflect border the blur itself uses.
        xp = torch.cat([x, x.flip(-1)[..., 1:-1]], dim=-1) if W > 2 else x
        xp = torch.cat([xp, xp.flip(-2)[..., 1:-1, :]], dim=-2) if H > 2 else xp
    elif boundary == "reflect":
        ph, pw = min(psf.shape[-2], H - 1), min(psf.shape[-1], W - 1)
        xp = F.pad(x, (pw, pw, ph, ph), mode="reflect")
    else:
        xp = x
    Hp, Wp = xp.shape[-2:]
    Hf = _transfer(psf, (Hp, Wp))  # (1 or B, 1, Hp, Wp//2+1)
    denom = Hf.real**2 + Hf.imag**2
    if reg == "laplacian":
        L = _transfer(_laplacian(x.dtype, x.device), (Hp, Wp))
        denom = denom + k_t * (L.real**2 + L.imag**2)
    else:
        denom = denom + k_t
    filt = torch.conj(Hf) / denom
    if reg == "none":
        # A constant K also damps the mean (gain 1 / (1 + K) at DC): rescale so flat regions keep their value.
        dc = (filt[..., :1, :1] * Hf[..., :1, :1]).real
        filt = filt / dc
    out = torch.fft.irfft2(filt * torch.fft.rfft2(xp), s=(Hp, Wp))
    if boundary == "symmetric":
        out = out[..., :H, :W]
    elif boundary == "reflect":
        out = out[..., ph : ph + H, pw : pw + W]
    return out.clamp(0.0, 1.0) if clip else out


def _wiener_filter(Hf: torch.Tensor, k_t: torch.Tensor, reg: str, L: torch.Tensor | None) -> torch.Tensor:
    """Real transfer H / (H² + K Λ²) of a real H (DCT-I domain), unit gain at DC for ``reg="none"``."""
    filt = Hf / (Hf * Hf + (k_t * L * L if reg == "laplacian" else k_t))
    if reg == "none":
        filt = filt / (filt[..., :1, :1] * Hf[..., :1, :1])
    return filt


def _wiener_even(x: torch.Tensor, psf: torch.Tensor, k_t: torch.Tensor, reg: str, clip: bool) -> torch.Tensor:
    """``boundary="symmetric"`` for a PSF symmetric in each axis, in the DCT-I domain (see the module doc)."""
    B, C, H, W = x.shape
    dev = str(x.device)
    ch, ih = _dct1(H, x.dtype, dev)
    cw, iw = _dct1(W, x.dtype, dev)
    Hf = _even_transfer(psf, (H, W))  # (1 or B, 1, H, W)
    L = _even_transfer(_laplacian(x.dtype, x.device), (H, W)) if reg == "laplacian" else None
    filt = _wiener_filter(Hf, k_t, reg, L)
    spec = ch @ (x @ cw.T)  # (B, C, H, W): the DFT of the mirrored image, its first H × W frequencies
    out = ih @ ((filt * spec) @ iw.T)
    return out.clamp(0.0, 1.0) if clip else out


class Wiener(nn.Module):
    """``denoise=wiener``: Wiener deconvolution of a Gaussian blur, with a learnable K (and PSF sigma).

    Args:
        sigma: PSF standard deviation in pixels; ``None`` = blind: estimated per image from its edges
            (:func:`selfmodel.denoise.estimate.estimate_blur_sigma`).
        kernel_size: PSF side (odd); ``None`` = 2ceil(3σ)+1.
        k: initial noise-to-signal ratio K (> 0), stored as log K (a parameter).
        reg: "none" or "laplacian" (see :func:`wiener_deconvolve`).
        boundary: see :func:`wiener_deconvolve`.
        min_sigma: in blind mode, images whose estimated blur is below this are returned unchanged.
        sigma_scale: in blind mode the PSF σ is ``sigma_scale`` × the estimate (learnable). The estimate is
            calibrated on simulated arm renders (:data:`selfmodel.denoise.estimate.BLUR_CALIBRATION`), so 1.0
            is unbiased; on white a little more (1.1) gains ~0.3 dB at σ = 3, in clutter it rings.
        tuned_path: a file written by ``python -m selfmodel.denoise.tune`` whose parameters replace the initial
            ones (it must come from a Wiener of the same mode, blind or known σ).

    Input (B, C, H, W) in [0, 1] → output of the same shape in [0, 1].
    """

    def __init__(
        self,
        sigma: float | None = None,
        kernel_size: int | None = None,
        k: float = 1e-3,
        reg: str = "none",
        boundary: str = "symmetric",
        min_sigma: float = 0.3,
        sigma_scale: float = 1.0,
        tuned_path: str | None = None,
    ) -> None:
        super().__init__()
        if sigma is not None and (not math.isfinite(float(sigma)) or float(sigma) <= 0):
            raise ValueError(f"denoise.sigma must be > 0 or null (blind), got {sigma}")
        if not float(k) > 0:
            raise ValueError(f"denoise.k must be > 0, got {k}")
        if not float(sigma_scale) > 0:
            raise ValueError(f"denoise.sigma_scale must be > 0, got {sigma_scale}")
        if kernel_size is not None:
            check_odd("denoise.kernel_size", kernel_size)
        if reg not in _REGS:
            raise ValueError(f"denoise.reg must be one of {list(_REGS)}, got {reg!r}")
        if boundary not in _BOUNDARIES:
            raise ValueError(f"denoise.boundary must be one of {list(_BOUNDARIES)}, got {boundary!r}")
        self.blind = sigma is None
        if self.blind:
            self.log_sigma_scale = nn.Parameter(torch.tensor(math.log(float(sigma_scale))))
        else:
            self.log_sigma = nn.Parameter(torch.tensor(math.log(float(sigma))))
        self.log_k = nn.Parameter(torch.tensor(math.log(float(k))))
        self.kernel_size = None if kernel_size is None else int(kernel_size)
        self.reg, self.boundary, self.min_sigma = reg, boundary, float(min_sigma)
        if tuned_path is not None:
            load_tuned(tuned_path, self)

    @property
    def k(self) -> torch.Tensor:
        return self.log_k.exp()

    def forward(self, x: torch.Tensor, estimate: torch.Tensor | None = None) -> torch.Tensor:
        """Deconvolve ``x``. In blind mode ``estimate`` (B,) is the blur σ already estimated (by ``auto``'s
        detector); ``None`` estimates it here. A configured σ ignores ``estimate``."""
        check_image(x)
        B = x.shape[0]
        if self.blind:
            est = estimate_blur_sigma(x) if estimate is None else estimate
            est = torch.as_tensor(est, dtype=x.dtype, device=x.device).reshape(-1).expand(B)
            keep = est.detach() < self.min_sigma
            sigma = torch.where(keep, torch.ones_like(est), est) * self.log_sigma_scale.exp()
        else:
            keep = torch.zeros(B, dtype=torch.bool, device=x.device)
            sigma = self.log_sigma.exp().expand(B)
        if bool(keep.all()):
            return x
        out = wiener_deconvolve(x, gaussian_psf(sigma, self.kernel_size), self.k, self.reg, self.boundary)
        return torch.where(keep.view(-1, 1, 1, 1), x, out)

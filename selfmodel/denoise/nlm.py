"""Non-Local Means (Buades et al. 2005), batched and vectorised in torch, differentiable in h and the input.

``x̂(p) = Σ_s w_s(p) x(p + s) / Σ_s w_s(p)`` over the shifts s of the search window, with
``w_s(p) = exp(-max(d²_s(p) - 2σ², 0) / h²)`` and d²_s(p) the mean squared difference of the patches around
p and p + s (over the patch pixels and the channels). Subtracting 2σ², the expected distance of two patches of
pure noise, is scikit-image's ``denoise_nl_means(sigma=...)`` convention. The loop runs over shifts, not
pixels: each shift is a few whole-image tensor operations, the patch sum an integral image; a shift and its
opposite share one patch distance (d²_{-s}(p) = d²_s(p - s)), so only half of them are computed.
h and σ are in 0–255 units, like the noise levels in the configs.

Clipping: the corruption is ``y = clip(x + n, 0, 1)``, so near 0 and 1 an average of noisy pixels is biased
towards the middle (on a white wall by σ/√(2π), 4 grey levels at σ = 10, which alone caps PSNR at 36 dB).
:func:`declip_mean` inverts the mean of a clipped Gaussian, ``m = E[clip(μ + σ n, 0, 1)]``, for μ in [0, 1]:
``nlm(..., declip=True)`` (the :class:`NLM` default) applies it to the weighted mean at every pixel.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from selfmodel.checks import check_image, check_odd
from selfmodel.denoise.estimate import estimate_noise_sigma
from selfmodel.denoise.tuned_file import load_tuned


def _per_image(v: torch.Tensor | float, B: int, like: torch.Tensor, name: str) -> torch.Tensor:
    t = torch.as_tensor(v, dtype=like.dtype, device=like.device).reshape(-1)
    if t.numel() not in (1, B):
        raise ValueError(f"{name} must be a scalar or have one value per image ({B}), got {t.numel()} values")
    if (t.detach() < 0).any() or not torch.isfinite(t.detach()).all():
        raise ValueError(f"{name} must be finite and >= 0, got {t.detach().tolist()}")
    return t.expand(B).reshape(B, 1, 1, 1)


def _box_sum(d: torch.Tensor, p: int) -> torch.Tensor:
    """Sum over p×p windows (valid region) of a (N, 1, h, w) tensor: separable running adds of shifted views
    (faster here than an integral image or a convolution for patch sides up to ~9)."""
    if p == 1:
        return d
    h, w = d.shape[-2:]
    r = d[..., :, 0 : w - p + 1] + d[..., :, 1 : w - p + 2]
    for i in range(2, p):
        r = r.add_(d[..., :, i : w - p + 1 + i]) if not r.requires_grad else r + d[..., :, i : w - p + 1 + i]
    o = r[..., 0 : h - p + 1, :] + r[..., 1 : h - p + 2, :]
    for i in range(2, p):
        o = o.add_(r[..., i : h - p + 1 + i, :]) if not o.requires_grad else o + r[..., i : h - p + 1 + i, :]
    return o


def _channel_sum(d: torch.Tensor) -> torch.Tensor:
    if d.shape[1] == 1:
        return d
    out = d[:, 0:1] + d[:, 1:2]
    for c in range(2, d.shape[1]):
        out = out + d[:, c : c + 1]
    return out


#: Log-weights are clamped here: exp(-60) ≈ 1e-26 is nothing beside the centre's weight 1 (float32 keeps 7
#: digits), and it keeps exp and the products out of float32's denormals, an order of magnitude slower on a CPU
#: (a cluttered image at low σ, where most patch distances are far above h², ran at two thirds of the speed).
_MIN_LOG_WEIGHT = -60.0


def _nlm_chunk(
    x: torch.Tensor, h: torch.Tensor, var2: torch.Tensor, patch_size: int, search_size: int
) -> torch.Tensor:
    B, C, H, W = x.shape
    pr, sr = patch_size // 2, search_size // 2
    R = pr + 2 * sr  # a distance computed for +s is reused at p - s: the region grows by sr on each side
    if min(H, W) <= R:
        raise ValueError(
            f"NLM patch_size {patch_size} + search_size {search_size} too large for {(H, W)} images"
        )
    grad = torch.is_grad_enabled() and (x.requires_grad or h.requires_grad)
    xp = F.pad(x, (R, R, R, R), mode="reflect")
    # exp(-max(d² - 2σ², 0) / h²) = exp(min(a - b·S, 0)) with S the patch sum of squared differences.
    scale = 1.0 / ((h**2).clamp_min(1e-12) * (C * patch_size**2))
    offset = var2 / (h**2).clamp_min(1e-12)
    # Patch distances on the region of centres grown by sr on each side (pixel p - s' for |s'| <= sr).
    He, We = H + 2 * sr, W + 2 * sr
    centre = xp[..., sr : sr + He + 2 * pr, sr : sr + We + 2 * pr]
    acc = x.clone()  # the zero shift: weight exp(0) = 1 (skimage keeps it too)
    wsum = torch.ones((B, 1, H, W), dtype=x.dtype, device=x.device)
    shifts = [(dy, dx) for dy in range(0, sr + 1) for dx in range(-sr, sr + 1) if (dy, dx) > (0, 0)]
    for dy, dx in shifts:
        other = xp[..., sr + dy : sr + dy + He + 2 * pr, sr + dx : sr + dx + We + 2 * pr]
        diff = other - centre
        sq = diff * diff if grad else diff.mul_(diff)
        S = _box_sum(_channel_sum(sq), patch_size)  # (B, 1, He, We): between q and q + s
        w = torch.exp(torch.clamp(offset - S * scale, _MIN_LOG_WEIGHT, 0.0))
        # +s at pixel p: q = p, neighbour x(p + s); -s at p: q = p - s (same distance), neighbour x(p - s).
        w_pos = w[..., sr : sr + H, sr : sr + W]
        w_neg = w[..., sr - dy : sr - dy + H, sr - dx : sr - dx + W]
        n_pos = xp[..., R + dy : R + dy + H, R + dx : R + dx + W]
        n_neg = xp[..., R - dy : R - dy + H, R - dx : R - dx + W]
        if grad:
            acc = acc + w_pos * n_pos + w_neg * n_neg
            wsum = wsum + w_pos + w_neg
        else:
            acc.addcmul_(w_pos, n_pos).addcmul_(w_neg, n_neg)
            wsum.add_(w_pos).add_(w_neg)
    return acc / wsum


_INV_SQRT_2PI = 1.0 / math.sqrt(2.0 * math.pi)
_INV_SQRT_2 = 1.0 / math.sqrt(2.0)
# Beyond 8σ from a bound its clipped mass (< 1e-15) is nothing; clamping there also keeps erfc and exp out of
# float32's denormals, which are an order of magnitude slower on a CPU.
_FAR = 8.0


def _clipped_mean_and_inside(mu: torch.Tensor, sigma: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    a = (mu / sigma).clamp_max(_FAR)  # distance to 0 in σ
    b = ((1.0 - mu) / sigma).clamp_max(_FAR)  # distance to 1 in σ
    above = 0.5 * torch.erfc(b * _INV_SQRT_2)  # P(clipped to 1)
    inside = 1.0 - above - 0.5 * torch.erfc(a * _INV_SQRT_2)
    pdfs = (torch.exp(-0.5 * a * a) - torch.exp(-0.5 * b * b)) * _INV_SQRT_2PI
    return mu * inside + sigma * pdfs + above, inside


def clipped_mean(mu: torch.Tensor, sigma: torch.Tensor | float) -> torch.Tensor:
    """``E[clip(μ + σ n, 0, 1)]`` for n ~ N(0, 1), elementwise (μ in [0, 1], σ > 0 in [0, 1] units, broadcastable).

    With a = μ/σ and b = (1 - μ)/σ: μ (1 - Φ(-a) - Φ(-b)) + σ (φ(a) - φ(b)) + Φ(-b). Its derivative in μ is
    1 - Φ(-a) - Φ(-b), the probability that a sample is not clipped."""
    s = torch.as_tensor(sigma, dtype=mu.dtype, device=mu.device)
    return _clipped_mean_and_inside(mu, s)[0]


def declip_mean(m: torch.Tensor, sigma: torch.Tensor | float, iters: int = 3) -> torch.Tensor:
    """The μ in [0, 1] whose clipped mean (:func:`clipped_mean`) is ``m``: the unbiased value behind an average
    of pixels ``clip(μ + σ n, 0, 1)``.

    Newton's method from μ = m, which converges monotonically (the clipped mean is concave above 1/2 and
    convex below) and quadratically: 3 steps reach float32 precision at any σ. ``m`` outside
    [clipped_mean(0), clipped_mean(1)] maps to 0 or 1. The steps before the last run without autograd; the
    last one gives the value and its first-order gradient (dμ/dm = 1 / P(not clipped)).

    Args:
        m: (B, C, H, W) means in [0, 1].
        sigma: noise σ in [0, 1] units (no gradient), a scalar or broadcastable (e.g. (B, 1, 1, 1)); 0 returns
            ``m`` unchanged.
        iters: Newton steps (>= 1).

    Returns:
        μ, the shape of ``m``, in [0, 1].
    """
    s = torch.as_tensor(sigma, dtype=m.dtype, device=m.device).detach()
    if bool((s <= 0).all()):
        return m
    s = s.clamp_min(1e-4)
    lo = _clipped_mean_and_inside(torch.zeros_like(s), s)[0]
    hi = _clipped_mean_and_inside(torch.ones_like(s), s)[0]
    target = torch.minimum(torch.maximum(m, lo), hi)

    def step(mu: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        f, inside = _clipped_mean_and_inside(mu, s)
        return (mu - (f - target) / inside.clamp_min(1e-6)).clamp(0.0, 1.0)

    with torch.no_grad():
        mu, t = target.detach(), target.detach()
        for _ in range(max(int(iters), 1) - 1):
            mu = step(mu, t)
    return step(mu, target)


def nlm(
    x: torch.Tensor,
    h: torch.Tensor | float,
    patch_size: int = 3,
    search_size: int = 13,
    sigma: torch.Tensor | float | None = None,
    declip: bool = False,
) -> torch.Tensor:
    """Non-Local Means of each image.

    Args:
        x: (B, C, H, W) noisy image in [0, 1].
        h: filtering strength in 0–255 units (scalar or (B,)); ~0.6–0.9 σ is a good choice. Differentiable.
        patch_size: odd patch side (3 = 3×3 patches).
        search_size: odd side of the search window (13 = shifts of up to ±6 px).
        sigma: noise σ in 0–255 units (scalar or (B,)) subtracted from the patch distances as 2σ²;
            ``None`` estimates it per image (:func:`selfmodel.denoise.estimate.estimate_noise_sigma`); 0 turns
            the offset off (textbook NLM).
        declip: undo the clipping bias of the weighted means with σ (:func:`declip_mean`); False: textbook NLM.

    Returns:
        (B, C, H, W) in [0, 1].
    """
    check_image(x)
    patch_size = check_odd("NLM patch_size", patch_size)
    search_size = check_odd("NLM search_size", search_size)
    B = x.shape[0]
    h_t = _per_image(h, B, x, "NLM h") / 255.0
    if (h_t.detach() == 0).any():
        raise ValueError(f"NLM h must be > 0, got {torch.as_tensor(h).tolist()}")
    s_t = estimate_noise_sigma(x).to(x.dtype) if sigma is None else sigma
    s_t = _per_image(s_t, B, x, "NLM sigma") / 255.0
    var2 = 2.0 * s_t.detach() ** 2
    if torch.is_grad_enabled() and (x.requires_grad or h_t.requires_grad):
        out = _nlm_chunk(x, h_t, var2, patch_size, search_size)
    else:
        # Without autograd, a few images at a time keep every per-shift tensor in cache.
        H, W = x.shape[-2:]
        n = max(1, 40_000 // (H * W))
        parts = [
            _nlm_chunk(x[i : i + n], h_t[i : i + n], var2[i : i + n], patch_size, search_size)
            for i in range(0, B, n)
        ]
        out = torch.cat(parts)
    return declip_mean(out, s_t) if declip else out


#: σ (0–255) at which h = h_factor × σ exactly; see :class:`NLM`.
H_REFERENCE_SIGMA = 25.0


class NLM(nn.Module):
    """``denoise=nlm``: Non-Local Means with h = ``h_factor`` × σ × (25 / σ)^``h_power`` (σ given or estimated).

    On the simulated arm (100×100, thin links, white or cluttered backgrounds) 3×3 patches beat 5×5 at every σ
    (by 0.3–0.9 dB), and the best h/σ falls as σ grows (≈ 0.9 at σ = 10, 0.7 at 25, 0.5 at 50 in clutter; flat on
    white): ``h_power`` = 0.3 follows that, 0 gives the textbook h = ``h_factor`` × σ.

    Args:
        h_factor: h / σ at σ = 25, stored as a log parameter (learnable, for task-aware tuning).
        sigma: noise σ (0–255) if known; ``None`` estimates it per image.
        patch_size, search_size: odd sides (see :func:`nlm`).
        min_sigma: images whose σ (given or estimated) is below this are returned unchanged.
        h_power: how much faster than σ the strength falls off, in [0, 1] (a constant, not tuned: one noise
            level cannot identify it).
        declip: undo the clipping bias of the weighted means (:func:`declip_mean`). The noise is clipped at 0
            and 1, so on a saturated background (the white wall) the plain average sits σ/√(2π) too dark.
        tuned_path: a file written by ``python -m selfmodel.denoise.tune denoise=nlm`` whose ``h_factor``
            replaces the one given here.

    Input (B, C, H, W) in [0, 1] → output of the same shape in [0, 1].
    """

    def __init__(
        self,
        h_factor: float = 0.7,
        sigma: float | None = None,
        patch_size: int = 3,
        search_size: int = 13,
        min_sigma: float = 2.0,
        h_power: float = 0.3,
        declip: bool = True,
        tuned_path: str | None = None,
    ) -> None:
        super().__init__()
        if not float(h_factor) > 0:
            raise ValueError(f"denoise.h_factor must be > 0, got {h_factor}")
        if sigma is not None and not float(sigma) >= 0:
            raise ValueError(f"denoise.sigma must be >= 0 or null (estimated), got {sigma}")
        if not 0 <= float(h_power) <= 1:
            raise ValueError(f"denoise.h_power must be in [0, 1], got {h_power}")
        if not float(min_sigma) > 0:
            raise ValueError(f"denoise.min_sigma must be > 0, got {min_sigma}")
        self.log_h_factor = nn.Parameter(torch.tensor(float(h_factor)).log())
        self.sigma = None if sigma is None else float(sigma)
        self.patch_size = check_odd("denoise.patch_size", patch_size)
        self.search_size = check_odd("denoise.search_size", search_size)
        self.min_sigma = float(min_sigma)
        self.h_power = float(h_power)
        self.declip = bool(declip)
        if tuned_path is not None:
            load_tuned(tuned_path, self)

    @property
    def h_factor(self) -> torch.Tensor:
        return self.log_h_factor.exp()

    def strength(self, sigma: torch.Tensor) -> torch.Tensor:
        """h (0–255) for noise σ (0–255, > 0), differentiable in ``h_factor``."""
        return self.h_factor * sigma * (H_REFERENCE_SIGMA / sigma) ** self.h_power

    def forward(self, x: torch.Tensor, sigma: torch.Tensor | None = None) -> torch.Tensor:
        """Denoise ``x``; ``sigma`` (B,) in 0–255 overrides the configured/estimated σ (used by ``auto``)."""
        check_image(x)
        if sigma is None:
            sigma = estimate_noise_sigma(x) if self.sigma is None else torch.full((x.shape[0],), self.sigma)
        sigma = torch.as_tensor(sigma, dtype=x.dtype, device=x.device).reshape(-1).expand(x.shape[0])
        keep = sigma < self.min_sigma
        if bool(keep.all()):
            return x
        s = sigma.clamp_min(self.min_sigma)
        out = nlm(x, self.strength(s), self.patch_size, self.search_size, s, declip=self.declip)
        return torch.where(keep.view(-1, 1, 1, 1), x, out)

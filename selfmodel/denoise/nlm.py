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

from selfmodel.base.checks import check_image, check_odd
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
    (faster here than an integral image or a convolution for patch sides up to ~9). Autograd-friendly."""
    if p == 1:
        return d
    h, w = d.shape[-2:]
    r = d[..., :, 0 : w - p + 1] + d[..., :, 1 : w - p + 2]
    for i in range(2, p):
        r = r + d[..., :, i : w - p + 1 + i]
    o = r[..., 0 : h - p + 1, :] + r[..., 1 : h - p + 2, :]
    for i in range(2, p):
        o = o + r[..., i : h - p + 1 + i, :]
    return o


#: Log-weights are clamped here: exp(-60) ≈ 1e-26 is nothing beside the centre's weight 1 (float32 keeps 7
#: digits), and it keeps exp and the products out of float32's denormals, an order of magnitude slower on a CPU
#: (a cluttered image at low σ, where most patch distances are far above h², ran at two thirds of the speed).
_MIN_LOG_WEIGHT = -60.0
#: The weights are computed as 2^(log₂e · log-weight): torch's exp2 is about twice as fast as exp on a CPU
#: (AVX2), and the factor log₂e folds into the per-image scale and offset, so it costs nothing.
_LOG2E = 1.0 / math.log(2.0)


def _geometry(H: int, W: int, patch_size: int, search_size: int) -> tuple[int, int, int]:
    pr, sr = patch_size // 2, search_size // 2
    R = pr + 2 * sr  # a distance computed for +s is reused at p - s: the region grows by sr on each side
    if min(H, W) <= R:
        raise ValueError(
            f"NLM patch_size {patch_size} + search_size {search_size} too large for {(H, W)} images"
        )
    return pr, sr, R


def _half_shifts(sr: int) -> list[tuple[int, int]]:
    """The shifts s > 0 of a (2sr + 1)² window in raster order; -s is served by the same distance."""
    return [(dy, dx) for dy in range(0, sr + 1) for dx in range(-sr, sr + 1) if (dy, dx) > (0, 0)]


def _nlm_reference(
    x: torch.Tensor, scale: torch.Tensor, offset: torch.Tensor, patch_size: int, search_size: int
) -> torch.Tensor:
    """NLM of x (B, C, H, W) at K strengths at once, out of place (autograd follows x, scale and offset).

    scale, offset: (B, K, 1, 1), the log₂-weight of a patch sum of squared differences S being
    ``min(offset - scale·S, 0)``. Returns (B, K, C, H, W). Every strength shares the patch distances."""
    B, C, H, W = x.shape
    pr, sr, R = _geometry(H, W, patch_size, search_size)
    xp = F.pad(x, (R, R, R, R), mode="reflect")
    He, We = H + 2 * sr, W + 2 * sr  # distances on the region of centres grown by sr on each side
    centre = xp[..., sr : sr + He + 2 * pr, sr : sr + We + 2 * pr]
    acc = x[:, None].expand(B, scale.shape[1], C, H, W)  # the zero shift: weight 2^0 = 1 (skimage keeps it)
    wsum = torch.ones((B, scale.shape[1], 1, H, W), dtype=x.dtype, device=x.device)
    for dy, dx in _half_shifts(sr):
        other = xp[..., sr + dy : sr + dy + He + 2 * pr, sr + dx : sr + dx + We + 2 * pr]
        diff = other - centre
        S = _box_sum((diff * diff).sum(dim=1, keepdim=True), patch_size)  # (B, 1, He, We): q to q + s
        w = torch.exp2(torch.clamp(offset - S * scale, _MIN_LOG_WEIGHT * _LOG2E, 0.0))[:, :, None]
        # +s at pixel p: q = p, neighbour x(p + s); -s at p: q = p - s (same distance), neighbour x(p - s).
        w_pos = w[..., sr : sr + H, sr : sr + W]
        w_neg = w[..., sr - dy : sr - dy + H, sr - dx : sr - dx + W]
        n_pos = xp[:, None, :, R + dy : R + dy + H, R + dx : R + dx + W]
        n_neg = xp[:, None, :, R - dy : R - dy + H, R - dx : R - dx + W]
        acc = acc + w_pos * n_pos + w_neg * n_neg
        wsum = wsum + w_pos + w_neg
    return acc / wsum


def _window_sum_steps(src: torch.Tensor, p: int, dim: int, out: torch.Tensor) -> list[tuple[torch.Tensor, ...]]:
    """Additions ``(dst, a, b)`` (dst = a + b, in order) that leave in ``out`` the sums of ``p`` consecutive
    entries of ``src`` along ``dim`` (valid region, odd p >= 3): sums over 2, 4, 8, ... entries by doubling,
    then one term per binary digit of p (5 = 4 + 1: three additions instead of four)."""
    L, steps = src.shape[dim], []
    runs, k = {1: src}, 1
    while 2 * k <= p:
        n = L - 2 * k + 1
        shape = list(src.shape)
        shape[dim] = n
        t = src.new_empty(shape)
        steps.append((t, runs[k].narrow(dim, 0, n), runs[k].narrow(dim, k, n)))
        runs[2 * k], k = t, 2 * k
    n, pos, rem = L - p + 1, k, p - k
    first = True
    for d in sorted((d for d in runs if d & rem), reverse=True):
        steps.append((out, runs[k].narrow(dim, 0, n) if first else out, runs[d].narrow(dim, pos, n)))
        first, pos = False, pos + d
    return steps


class _Plan:
    """Buffers and views of the fast NLM path for chunks of ``b`` images: built once per call, so the loop over
    the shifts indexes nothing and allocates nothing."""

    def __init__(self, b: int, C: int, H: int, W: int, K: int, patch_size: int, search_size: int, like: torch.Tensor):
        pr, sr, R = _geometry(H, W, patch_size, search_size)
        He, We = H + 2 * sr, W + 2 * sr
        Hd, Wd = He + 2 * pr, We + 2 * pr

        def new(*shape: int) -> torch.Tensor:
            return torch.empty(shape, dtype=like.dtype, device=like.device)

        self.R, self.C = R, C
        self.xp1 = new(b, 1, C + 1, H + 2 * R, W + 2 * R)  # the padded chunk and an all-ones channel (Σ w)
        self.xp1[:, :, C].fill_(1.0)
        self.xp = self.xp1[:, 0, :C]
        self.centre = self.xp[..., sr : sr + Hd, sr : sr + Wd]
        self.D = new(b, C, Hd, Wd)  # differences of the shifted patches' pixels
        self.S = new(b, 1, 1, He, We)  # patch sums of squared differences
        self.CS = self.S[:, 0, 0] if patch_size == 1 else new(b, Hd, Wd)  # their channel sum
        RH = new(b, Hd, We)  # horizontal window sums
        self.box = [] if patch_size == 1 else (
            _window_sum_steps(self.CS, patch_size, 2, RH) + _window_sum_steps(RH, patch_size, 1, self.S[:, 0, 0])
        )
        self.Wt = new(b, K, 1, He, We)  # log-weights, then weights, of every strength
        self.acc = new(b, K, C + 1, H, W)  # Σ w·x and, last channel, Σ w
        self.neg_scale, self.offset = new(b, K, 1, 1, 1), new(b, K, 1, 1, 1)
        self.zero_shift = self.xp1[..., R : R + H, R : R + W]
        # Per shift s: the other patch's pixels, then (weight, neighbour) at +s and at -s (see _nlm_reference).
        self.shifts = [
            (
                self.xp[..., sr + dy : sr + dy + Hd, sr + dx : sr + dx + Wd],
                self.Wt[..., sr : sr + H, sr : sr + W],
                self.xp1[..., R + dy : R + dy + H, R + dx : R + dx + W],
                self.Wt[..., sr - dy : sr - dy + H, sr - dx : sr - dx + W],
                self.xp1[..., R - dy : R - dy + H, R - dx : R - dx + W],
            )
            for dy, dx in _half_shifts(sr)
        ]

    def run(self, x: torch.Tensor, scale: torch.Tensor, offset: torch.Tensor, out: torch.Tensor) -> None:
        """NLM of the chunk x (b, C, H, W) into out (b, K, C, H, W); scale, offset (b, K, 1, 1)."""
        C, R = self.C, self.R
        self.xp.copy_(F.pad(x, (R, R, R, R), mode="reflect"))
        acc, D, CS, S, Wt = self.acc, self.D, self.CS, self.S, self.Wt
        acc.copy_(self.zero_shift.expand_as(acc))  # the zero shift: weight 2^0 = 1
        self.neg_scale.copy_(scale.unsqueeze(-1)).neg_()
        self.offset.copy_(offset.unsqueeze(-1))
        neg_scale, off, lo = self.neg_scale, self.offset, _MIN_LOG_WEIGHT * _LOG2E
        channels = [D[:, c] for c in range(C)]
        for other, w_pos, n_pos, w_neg, n_neg in self.shifts:
            torch.sub(other, self.centre, out=D)
            torch.mul(channels[0], channels[0], out=CS)
            for d in channels[1:]:
                CS.addcmul_(d, d)
            for dst, a, b in self.box:
                torch.add(a, b, out=dst)
            torch.mul(S, neg_scale, out=Wt)
            Wt.add_(off).clamp_(lo, 0.0).exp2_()
            acc.addcmul_(w_pos, n_pos)
            acc.addcmul_(w_neg, n_neg)
        torch.div(acc[:, :, :C], acc[:, :, C:], out=out)


#: Pixels of one chunk of the fast path (4 images of 100×100): its buffers then stay near a core's cache, while
#: each operation still covers enough pixels that the per-operation overhead of torch does not dominate.
_FAST_CHUNK_PIXELS = 40_000


def _nlm_fast(
    x: torch.Tensor, scale: torch.Tensor, offset: torch.Tensor, patch_size: int, search_size: int
) -> torch.Tensor:
    """:func:`_nlm_reference` without autograd: the same arithmetic, a few images at a time, every per-shift
    tensor a preallocated buffer written in place (a fresh tensor per operation cost more in page faults than
    the arithmetic, and the per-operation overhead of indexing was a third of the time), the weight sum carried
    as an extra all-ones channel of the accumulator, and the patch sums' additions halved by doubling."""
    B, C, H, W = x.shape
    K = scale.shape[1]
    n = max(1, _FAST_CHUNK_PIXELS // (H * W))
    out = torch.empty((B, K, C, H, W), dtype=x.dtype, device=x.device)
    plans: dict[int, _Plan] = {}
    for s in range(0, B, n):
        b = min(n, B - s)
        if b not in plans:
            plans[b] = _Plan(b, C, H, W, K, patch_size, search_size, x)
        plans[b].run(x[s : s + b], scale[s : s + b], offset[s : s + b], out[s : s + b])
    return out


def nlm_strengths(
    x: torch.Tensor,
    h: torch.Tensor | float,
    patch_size: int = 3,
    search_size: int = 13,
    sigma: torch.Tensor | float | None = None,
) -> torch.Tensor:
    """Non-Local Means of each image at K strengths sharing one patch-distance computation (no declipping).

    Args:
        x: (B, C, H, W) noisy image in [0, 1].
        h: strengths in 0–255 units, (K,) for every image or (B, K) per image (a scalar is K = 1). Differentiable.
        patch_size, search_size, sigma: as in :func:`nlm`.

    Returns:
        (B, K, C, H, W): ``out[:, k]`` equals ``nlm(x, h[..., k], patch_size, search_size, sigma)``.

    Example:
        >>> y = torch.rand(2, 3, 32, 32)
        >>> nlm_strengths(y, torch.tensor([10.0, 20.0]), 3, 7, 25.0).shape
        torch.Size([2, 2, 3, 32, 32])
    """
    check_image(x)
    patch_size = check_odd("NLM patch_size", patch_size)
    search_size = check_odd("NLM search_size", search_size)
    B, C = x.shape[:2]
    h_t = torch.as_tensor(h, dtype=x.dtype, device=x.device)
    if h_t.ndim > 2 or (h_t.ndim == 2 and h_t.shape[0] not in (1, B)):
        raise ValueError(f"NLM h must be a scalar, (K,) or ({B}, K), got shape {tuple(h_t.shape)}")
    h_t = h_t.reshape(1, 1) if h_t.ndim == 0 else h_t.reshape(-1 if h_t.ndim == 2 else 1, h_t.shape[-1])
    K = h_t.shape[1]
    h_t = torch.stack([_per_image(h_t[:, k], B, x, "NLM h")[:, 0, 0, 0] for k in range(K)], 1) / 255.0
    if (h_t.detach() == 0).any():
        raise ValueError(f"NLM h must be > 0, got {torch.as_tensor(h).tolist()}")
    s_t = estimate_noise_sigma(x).to(x.dtype) if sigma is None else sigma
    s_t = _per_image(s_t, B, x, "NLM sigma") / 255.0
    h2 = (h_t**2).clamp_min(1e-12).view(B, K, 1, 1)
    # log₂ of exp(-max(d² - 2σ², 0) / h²) = min(offset - scale·S, 0), S the patch sum of squared differences.
    scale = _LOG2E / (h2 * (C * patch_size**2))
    offset = _LOG2E * 2.0 * s_t.detach() ** 2 / h2
    if torch.is_grad_enabled() and (x.requires_grad or h_t.requires_grad):
        return _nlm_reference(x, scale, offset, patch_size, search_size)
    return _nlm_fast(x, scale, offset, patch_size, search_size)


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
    h_t = torch.as_tensor(h, dtype=x.dtype, device=x.device).reshape(-1, 1)
    s_t = estimate_noise_sigma(x).to(x.dtype) if sigma is None else sigma
    out = nlm_strengths(x, h_t, patch_size, search_size, s_t)[:, 0]
    if declip:
        s_t = _per_image(s_t, x.shape[0], x, "NLM sigma") / 255.0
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

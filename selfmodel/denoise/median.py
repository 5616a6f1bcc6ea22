"""Median k×k filter with a reflect border, exact and differentiable, plus a learnable blend with the input.

Fast paths (all exact, built from ``torch.minimum``/``torch.maximum`` so autograd routes the gradient to the
selected pixel):
- 3×3: sort each vertical triple once (shared by three windows), then the median of nine is
  ``med3(max of the column minima, med3 of the column medians, min of the column maxima)`` (Paeth's method);
- 5×5 and 7×7: Batcher's odd-even merge sort pruned to the comparators the middle output depends on;
- larger windows: unfold and ``torch.median``.
The border is reflected without repeating the edge pixel (OpenCV's BORDER_REFLECT_101, torch's "reflect").
"""

from __future__ import annotations

import functools

import torch
import torch.nn.functional as F
from torch import nn

from selfmodel.base.checks import check_image, check_odd
from selfmodel.denoise.tuned_file import load_tuned

_BORDERS = ("reflect", "replicate")


def _sort2(a: torch.Tensor, b: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    return torch.minimum(a, b), torch.maximum(a, b)


def _med3(a: torch.Tensor, b: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
    return torch.maximum(torch.minimum(a, b), torch.minimum(torch.maximum(a, b), c))


def _median3x3(p: torch.Tensor, H: int, W: int) -> torch.Tensor:
    """Median of every 3×3 window of the (…, H + 2, W + 2) padded tensor ``p``."""
    a, b, c = p[..., 0:H, :], p[..., 1 : H + 1, :], p[..., 2 : H + 2, :]
    a, b = _sort2(a, b)
    b, c = _sort2(b, c)
    a, b = _sort2(a, b)  # now a <= b <= c per column
    lo = torch.maximum(torch.maximum(a[..., 0:W], a[..., 1 : W + 1]), a[..., 2 : W + 2])
    hi = torch.minimum(torch.minimum(c[..., 0:W], c[..., 1 : W + 1]), c[..., 2 : W + 2])
    mid = _med3(b[..., 0:W], b[..., 1 : W + 1], b[..., 2 : W + 2])
    return _med3(lo, mid, hi)


def _median3x3_nograd(p: torch.Tensor, H: int, W: int) -> torch.Tensor:
    """:func:`_median3x3` on (N, H + 2, W + 2) without autograd: cache-sized chunks, results written in place.

    Same comparisons, but no fresh full-size tensor per comparator (page faults dominated the plain version).
    """
    n = p.shape[0]
    chunk = max(1, 160_000 // (H * W))
    out = torch.empty((n, H, W), dtype=p.dtype, device=p.device)
    lo, mid, hi, t = (torch.empty((chunk, H, W + 2), dtype=p.dtype, device=p.device) for _ in range(4))
    L, M, U, T = (torch.empty((chunk, H, W), dtype=p.dtype, device=p.device) for _ in range(4))
    for s in range(0, n, chunk):
        q = p[s : s + chunk]
        m = q.shape[0]
        a, b, c = q[:, 0:H], q[:, 1 : H + 1], q[:, 2 : H + 2]
        lo_, mid_, hi_, t_ = lo[:m], mid[:m], hi[:m], t[:m]
        torch.minimum(a, b, out=lo_)
        torch.maximum(a, b, out=t_)
        torch.minimum(t_, c, out=mid_)
        torch.maximum(t_, c, out=hi_)
        torch.maximum(lo_, mid_, out=t_)
        torch.minimum(lo_, mid_, out=lo_)
        mid_, t_ = t_, mid_  # columns now sorted: lo_ <= mid_ <= hi_
        L_, M_, U_, T_ = L[:m], M[:m], U[:m], T[:m]
        torch.maximum(lo_[..., 0:W], lo_[..., 1 : W + 1], out=L_)
        torch.maximum(L_, lo_[..., 2:], out=L_)
        torch.minimum(hi_[..., 0:W], hi_[..., 1 : W + 1], out=U_)
        torch.minimum(U_, hi_[..., 2:], out=U_)
        x0, x1, x2 = mid_[..., 0:W], mid_[..., 1 : W + 1], mid_[..., 2:]
        torch.minimum(x0, x1, out=M_)
        torch.maximum(x0, x1, out=T_)
        torch.minimum(T_, x2, out=T_)
        torch.maximum(M_, T_, out=M_)
        o = out[s : s + m]
        torch.minimum(L_, M_, out=o)
        torch.maximum(L_, M_, out=T_)
        torch.minimum(T_, U_, out=T_)
        torch.maximum(o, T_, out=o)
    return out


@functools.lru_cache(maxsize=8)
def _median_network(n: int) -> tuple[tuple[int, int, bool, bool], ...]:
    """Comparators (i, j, need_min, need_max) of Batcher's odd-even merge sort on n wires the median needs."""
    size = 1 << (n - 1).bit_length()
    pairs = []
    p = 1
    while p < size:
        k = p
        while k >= 1:
            for j in range(k % p, size - k, 2 * k):
                for i in range(min(k, size - j - k)):
                    if (i + j) // (2 * p) == (i + j + k) // (2 * p):
                        pairs.append((i + j, i + j + k))
            k //= 2
        p *= 2
    needed, kept = {n // 2}, []
    for lo, hi in reversed(pairs):
        if hi >= n:  # a missing wire holds +inf: the comparator changes nothing
            continue
        if lo in needed or hi in needed:
            kept.append((lo, hi, lo in needed, hi in needed))
            needed.update((lo, hi))
    return tuple(reversed(kept))


def _median_sorting_network(p: torch.Tensor, k: int, H: int, W: int) -> torch.Tensor:
    v = [p[..., y : y + H, x : x + W] for y in range(k) for x in range(k)]
    for lo, hi, need_lo, need_hi in _median_network(k * k):
        a, b = v[lo], v[hi]
        if need_lo:
            v[lo] = torch.minimum(a, b)
        if need_hi:
            v[hi] = torch.maximum(a, b)
    return v[k * k // 2]


def median_filter(x: torch.Tensor, kernel_size: int = 3, border: str = "reflect") -> torch.Tensor:
    """Exact k×k median of each channel.

    Args:
        x: (B, C, H, W) floating image.
        kernel_size: odd window side k >= 1.
        border: "reflect" (BORDER_REFLECT_101: an impulse in a corner is not copied into its own window) or
            "replicate" (what ``cv2.medianBlur`` does; identical to it then).

    Returns:
        (B, C, H, W), each pixel one of its window's values (the gradient flows to that pixel).
    """
    check_image(x)
    k = check_odd("median kernel_size", kernel_size)
    if border not in _BORDERS:
        raise ValueError(f"median border must be one of {list(_BORDERS)}, got {border!r}")
    if k == 1:
        return x
    r = k // 2
    H, W = x.shape[-2:]
    if border == "reflect" and r >= min(H, W):
        raise ValueError(
            f"median kernel_size {k} too large for an image of size {(H, W)} with a reflect border"
        )
    B, C = x.shape[:2]
    p = F.pad(x, (r, r, r, r), mode=border)
    if k <= 7 and not (torch.is_grad_enabled() and x.requires_grad):
        p = p.reshape(B * C, H + 2 * r, W + 2 * r)
        if k == 3:
            return _median3x3_nograd(p, H, W).reshape(B, C, H, W)
        chunk = max(1, 160_000 // (H * W))
        parts = [_median_sorting_network(p[s : s + chunk], k, H, W) for s in range(0, B * C, chunk)]
        return torch.cat(parts).reshape(B, C, H, W)
    if k == 3:
        return _median3x3(p, H, W)
    if k <= 7:
        return _median_sorting_network(p, k, H, W)
    cols = F.unfold(p.reshape(B * C, 1, H + 2 * r, W + 2 * r), k)  # (B*C, k*k, H*W)
    return cols.median(dim=1).values.reshape(B, C, H, W)


def median_blend(x: torch.Tensor, kernel_size: int, blend: torch.Tensor | float = 1.0) -> torch.Tensor:
    """``lerp(x, median(x), blend)``: blend in [0, 1]; exactly the median at 1 and exactly ``x`` at 0."""
    a = torch.as_tensor(blend, dtype=x.dtype, device=x.device).clamp(0.0, 1.0)
    m = median_filter(x, kernel_size)
    if not (torch.is_grad_enabled() and a.requires_grad) and a.numel() == 1 and bool(a == 1):
        return m  # what lerp gives at 1, without a second pass over the image
    return torch.lerp(x, m, a)


class Median(nn.Module):
    """``denoise=median``: k×k median with a learnable blend ``a`` (output (1 - a)·x + a·median, a in [0, 1]).

    Args:
        kernel_size: odd window side.
        blend: initial a; 1.0 is the plain median.
        learn_blend: make a a parameter (for task-aware tuning) or a fixed buffer.
        tuned_path: a file written by ``python -m selfmodel.denoise.tune denoise=median`` whose blend replaces
            the one given here.
    """

    def __init__(
        self, kernel_size: int = 3, blend: float = 1.0, learn_blend: bool = True, tuned_path: str | None = None
    ) -> None:
        super().__init__()
        self.kernel_size = check_odd("median kernel_size", kernel_size)
        if not 0.0 <= float(blend) <= 1.0:
            raise ValueError(f"denoise.blend must be in [0, 1], got {blend}")
        t = torch.tensor(float(blend))
        if learn_blend:
            self.blend = nn.Parameter(t)
        else:
            self.register_buffer("blend", t)
        if tuned_path is not None:
            load_tuned(tuned_path, self)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return median_blend(x, self.kernel_size, self.blend)

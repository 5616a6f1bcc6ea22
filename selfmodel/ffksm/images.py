"""Whole silhouettes from a per-ray renderer: coarse to fine, in bounded chunks of rays.

The self-model renders rays (:meth:`selfmodel.ffksm.module.FFKSMModule.render_rays`: pixel indices of poses in,
silhouette values out). Scoring, validation, pictures and the tasks need every pixel of many poses, which is
this module's job:

- **Coarse to fine**: every second pixel of every second row first; full resolution then only within
  ``dilation`` px of where the coarse pass saw any silhouette (>= ``threshold``); the rest is 0. Links are >= 2 px
  wide, so a 2-px lattice cannot step over them (tested against the full render).
- **Chunks**: as many poses per call as fit ``chunk_rays`` rays (each pose padded to the group's largest pixel
  count, the padding rendered and dropped), and a pose with more pixels than that alone, in pieces; memory stays
  bounded and the per-call overhead is paid once per group, not once per pose.
"""

from __future__ import annotations

from collections.abc import Callable

import torch

from selfmodel.ffksm.samplers import dilate_masks

#: (q (P, J), pixel indices (P, R) long) -> silhouette values (P, R)
RayRenderer = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]


def render_pixels(render: RayRenderer, q: torch.Tensor, which: torch.Tensor, out: torch.Tensor,
                  chunk_rays: int) -> None:
    """Render the pixels where ``which`` (P, H*W) bool is True into ``out`` (P, H*W), at most ``chunk_rays``
    rays per call of ``render``.

    Example:
        >>> out = torch.zeros(3, 4)
        >>> render_pixels(lambda q, idx: idx.float(), torch.zeros(3, 1), torch.ones(3, 4, dtype=torch.bool), out, 5)
        >>> out[2].tolist()
        [0.0, 1.0, 2.0, 3.0]
    """
    budget = max(1, int(chunk_rays))
    counts = which.sum(1).tolist()
    order = torch.argsort((~which).to(torch.int8), dim=1, stable=True)  # each pose's pixels first
    p0 = 0
    while p0 < len(q):
        if counts[p0] > budget:  # one pose in pieces
            idx = order[p0, : counts[p0]]
            for r0 in range(0, idx.numel(), budget):
                part = idx[None, r0 : r0 + budget]
                out[p0, part[0]] = render(q[p0 : p0 + 1], part)[0]
            p0 += 1
            continue
        p1, widest = p0 + 1, counts[p0]
        while p1 < len(q) and counts[p1] <= budget and (p1 + 1 - p0) * max(widest, counts[p1]) <= budget:
            widest = max(widest, counts[p1])
            p1 += 1
        if widest:
            idx = order[p0:p1, :widest]
            values = render(q[p0:p1], idx)
            have = torch.tensor(counts[p0:p1], device=q.device)[:, None]
            real = torch.arange(widest, device=q.device)[None, :] < have
            rows = torch.arange(p0, p1, device=q.device)[:, None].expand_as(idx)
            out[rows[real], idx[real]] = values[real]
        p0 = p1


def render_silhouettes(render: RayRenderer, q: torch.Tensor, height: int, width: int, chunk_rays: int,
                       coarse_to_fine: bool = True, threshold: float = 0.02, dilation: int = 3) -> torch.Tensor:
    """Full silhouettes (P, 1, H, W) in [0, 1] of poses ``q`` (P, J) from a per-ray ``render``; see the module
    docstring.

    Example:
        >>> ball = lambda q, idx: ((idx // 8 - 3.5) ** 2 + (idx % 8 - 3.5) ** 2 < 6).float()
        >>> render_silhouettes(ball, torch.zeros(2, 1), 8, 8, 64).shape
        torch.Size([2, 1, 8, 8])
    """
    n = height * width
    out = torch.zeros(len(q), n, device=q.device)
    if not coarse_to_fine:
        render_pixels(render, q, torch.ones(len(q), n, dtype=torch.bool, device=q.device), out, chunk_rays)
        return out.reshape(len(q), 1, height, width)
    lattice = torch.zeros(height, width, dtype=torch.bool, device=q.device)
    lattice[::2, ::2] = True
    render_pixels(render, q, lattice.flatten().expand(len(q), -1), out, chunk_rays)
    seen = (out.reshape(len(q), 1, height, width) >= threshold).float()
    region = dilate_masks(seen, dilation).reshape(len(q), n) & ~lattice.flatten()[None]
    render_pixels(render, q, region, out, chunk_rays)
    return out.reshape(len(q), 1, height, width)

"""Samplers of the self-model, apart from the renderer (as nerfstudio splits them): which pixels a training
step looks at, which part of each pixel's ray can hold the arm, and which depths along it the field is asked
about.

- :func:`sample_pixels`: pixels per image, a mixture of uniform and robot-focused draws with importance
  weights that keep the loss an unbiased estimate of the full-image mean (:func:`dilate_masks` grows the focus).
- :func:`sphere_segment`: the part of each ray inside the workspace sphere, clipped to [near, far].
- :func:`stratified_depths`: one depth per equal bin of that segment, jittered in training, centred otherwise.
- :func:`occupied_depths`: the same depths spread over only the part of the segment an occupancy grid calls
  occupied (``sampling=occupied``).
- :class:`SphereSampler`: these for a batch of poses' rays, keeping only the rays that hit (that meet the sphere,
  or with an occupancy grid an occupied cell) (:class:`RaySamples` packs them per pose and scatters rendered
  values back).

Why occupied depths: FFKSM's silhouette sums the field's samples along a ray, so a ray whose chord through the
arm is shorter than the samples' spacing is black or white by chance. With 24 samples over the workspace
sphere's chord (about 2 cm apart) even the arm's exact body renders at 0.28x the nearest-neighbour baseline's
error, at 64 samples still 0.11x (``bench/ffksm_sampling.py``); the same 24 samples over the ~10 cm a ray spends
in occupied cells are 4 mm apart.

Rays come from the camera (:meth:`sim.camera.CameraSpec.rays`); composing samples into pixels is
:mod:`selfmodel.ffksm.render`'s job.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn


def sphere_segment(
    origins: torch.Tensor,
    dirs: torch.Tensor,
    centre: torch.Tensor,
    radius: float,
    near: float,
    far: float,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The part of each ray inside a sphere, clipped to [near, far].

    Only this segment can hold the robot, so samples elsewhere are wasted.

    Args:
        origins, dirs: (..., 3) ray origins and unit directions.
        centre: (3,) sphere centre; radius, near, far: metres.
    Returns:
        t_near (...,), t_far (...,), hit (...,) bool. Where ``hit`` is False both t are ``near``.

    Example:
        >>> o, d = torch.tensor([[1.0, 0, 0]]), torch.tensor([[-1.0, 0, 0]])
        >>> [v.tolist() for v in sphere_segment(o, d, torch.zeros(3), 0.3, 0.6, 1.4)]
        [[0.7000000476837158], [1.2999999523162842], [True]]
    """
    oc = origins - centre
    b = (oc * dirs).sum(-1)
    c = (oc * oc).sum(-1) - radius**2
    disc = b * b - c
    hit = disc > 0
    sq = torch.sqrt(disc.clamp_min(0))
    t0 = (-b - sq).clamp(near, far)
    t1 = (-b + sq).clamp(near, far)
    hit = hit & (t1 > t0)
    t0 = torch.where(hit, t0, torch.full_like(t0, near))
    t1 = torch.where(hit, t1, torch.full_like(t1, near))
    return t0, t1, hit


def stratified_depths(
    t_near: torch.Tensor,
    t_far: torch.Tensor,
    num_samples: int,
    generator: torch.Generator | None = None,
    jitter: bool = True,
) -> torch.Tensor:
    """Stratified depths on [t_near, t_far]: one sample per equal bin, jittered (training) or centred.

    Args:
        t_near, t_far: (...,) ray segment bounds.
    Returns:
        (..., num_samples) depths, increasing along the last dimension.

    Example:
        >>> stratified_depths(torch.tensor([0.0]), torch.tensor([1.0]), 4, jitter=False).tolist()
        [[0.125, 0.375, 0.625, 0.875]]
    """
    bins = torch.arange(num_samples, dtype=t_near.dtype, device=t_near.device)
    shape = (*t_near.shape, num_samples)
    if jitter:
        u = torch.rand(shape, generator=generator, dtype=t_near.dtype, device=t_near.device)
    else:
        u = torch.full(shape, 0.5, dtype=t_near.dtype, device=t_near.device)
    frac = (bins + u) / num_samples
    return t_near[..., None] + (t_far - t_near)[..., None] * frac


def occupied_depths(
    t_near: torch.Tensor,
    t_far: torch.Tensor,
    occupied: torch.Tensor,
    num_samples: int,
    generator: torch.Generator | None = None,
    jitter: bool = True,
) -> torch.Tensor:
    """Stratified depths over the occupied part of [t_near, t_far]: the segment is cut into M equal bins,
    ``occupied`` (..., M) says which may hold the body, and ``num_samples`` depths are spread evenly over those
    bins laid end to end (inverse-CDF sampling of the occupied bins), jittered or centred. A segment with no
    occupied bin gets :func:`stratified_depths`' depths.

    Args:
        t_near, t_far: (...,) segment bounds.
        occupied: (..., M) bool.
    Returns:
        (..., num_samples) depths, increasing along the last dimension.

    Example:
        >>> occ = torch.tensor([[False, True, True, False]])
        >>> occupied_depths(torch.tensor([0.0]), torch.tensor([4.0]), occ, 4, jitter=False).tolist()
        [[1.25, 1.75, 2.25, 2.75]]
    """
    m = occupied.shape[-1]
    w = occupied.to(t_near.dtype)
    none = w.sum(-1, keepdim=True) == 0
    w = torch.where(none, torch.ones_like(w), w)
    cdf = torch.cumsum(w, -1)
    total = cdf[..., -1:]
    shape = (*t_near.shape, num_samples)
    bins = torch.arange(num_samples, dtype=t_near.dtype, device=t_near.device)
    if jitter:
        u = torch.rand(shape, generator=generator, dtype=t_near.dtype, device=t_near.device)
    else:
        u = torch.full(shape, 0.5, dtype=t_near.dtype, device=t_near.device)
    target = (bins + u) / num_samples * total  # positions along the occupied bins laid end to end, in bins
    idx = torch.searchsorted(cdf.contiguous(), target.contiguous(), right=True).clamp_(max=m - 1)
    before = torch.gather(cdf, -1, idx) - torch.gather(w, -1, idx)
    frac = ((target - before) / torch.gather(w, -1, idx).clamp_min(1e-12)).clamp_(0.0, 1.0)
    return t_near[..., None] + (t_far - t_near)[..., None] * (idx.to(t_near.dtype) + frac) / m


@dataclass
class RaySamples:
    """The sample points of the rays that hit, packed per pose (hits first, up to the longest count).

    Attributes:
        points: (P, r_max, S, 3) world points. depths: (P, r_max, S) metres along each ray.
        order: (P, r_max) long: which of the R rays each packed row is. valid: (P, r_max) bool: a real hit
            (rows past a pose's count are padding). hit: (P, R) bool.
    """

    points: torch.Tensor
    depths: torch.Tensor
    order: torch.Tensor
    valid: torch.Tensor
    hit: torch.Tensor

    @property
    def empty(self) -> bool:
        return self.points.shape[1] == 0

    def scatter(self, values: torch.Tensor | None) -> torch.Tensor:
        """(P, R) per-ray values from packed ``values`` (P, r_max); 0 on rays that missed (and when empty)."""
        out = torch.zeros(self.hit.shape, dtype=self.points.dtype, device=self.hit.device)
        if self.empty or values is None:
            return out
        out = out.scatter(1, self.order, values * self.valid)
        return torch.where(self.hit, out, torch.zeros_like(out))


class SphereSampler(nn.Module):
    """Stratified samples on the part of each ray inside the workspace sphere (centred on the base origin).

    Args:
        num_samples: depth samples per ray (>= 2).
        radius: workspace sphere radius, metres (every movable link point lies inside it).
        near, far: the camera's depth range along each ray, metres.

    Example:
        >>> s = SphereSampler(8, 0.3, 0.6, 1.4)
        >>> o, d = torch.tensor([[[1.0, 0, 0], [1.0, 0, 0]]]), torch.tensor([[[-1.0, 0, 0], [0, 0, 1.0]]])
        >>> samples = s(o, d, jitter=False)
        >>> samples.points.shape, samples.hit.tolist()
        (torch.Size([1, 1, 8, 3]), [[True, False]])
    """

    def __init__(self, num_samples: int = 24, radius: float = 0.35, near: float = 0.6, far: float = 1.4,
                 march_steps: int = 64) -> None:
        super().__init__()
        if num_samples < 2:
            raise ValueError(f"num_samples must be >= 2, got {num_samples}")
        if march_steps < 2:
            raise ValueError(f"march_steps must be >= 2, got {march_steps}")
        self.num_samples = num_samples
        self.radius = radius
        self.near, self.far = near, far
        self.march_steps = march_steps

    def forward(
        self,
        origins: torch.Tensor,
        dirs: torch.Tensor,
        generator: torch.Generator | None = None,
        jitter: bool = True,
        occupied: Callable[[torch.Tensor], torch.Tensor] | None = None,
        fallback: torch.Tensor | None = None,
    ) -> RaySamples:
        """Samples of the rays ``origins``, ``dirs`` (P, R, 3) of P poses; see :class:`RaySamples`.

        With ``occupied`` (world points (P, R, M, 3) -> (P, R, M) bool, e.g. an occupancy grid of the field)
        each segment is marched in ``march_steps`` bins and its depths spread over the occupied ones
        (:func:`occupied_depths`); a ray with none is a miss (rendered 0 without the field), except where
        ``fallback`` (P, R) bool is True: those keep :func:`stratified_depths` over the whole segment (a
        training ray on the robot that the grid misses still teaches the field).
        """
        centre = torch.zeros(3, dtype=origins.dtype, device=origins.device)
        t0, t1, hit = sphere_segment(origins, dirs, centre, self.radius, self.near, self.far)
        p, s = hit.shape[0], self.num_samples
        if occupied is not None and hit.any():
            m = self.march_steps
            mid = stratified_depths(t0, t1, m, jitter=False)
            occ = occupied(origins[:, :, None, :] + dirs[:, :, None, :] * mid[..., None]) & hit[..., None]
            any_occ = occ.any(-1)
            depths = occupied_depths(t0, t1, occ, s, generator=generator, jitter=jitter)
            if fallback is not None:
                hit = hit & (any_occ | fallback)
            else:
                hit = any_occ
        if not hit.any():
            none = torch.zeros(p, 0, dtype=torch.long, device=hit.device)
            return RaySamples(origins.new_zeros(p, 0, s, 3), origins.new_zeros(p, 0, s), none, none.bool(), hit)
        if occupied is None:
            depths = stratified_depths(t0, t1, s, generator=generator, jitter=jitter)  # (P, R, S)
        # Keep only rays that hit: pack them per pose up to the longest count, keeping the per-pose layout.
        counts = hit.sum(1)
        r_max = int(counts.max())
        order = torch.argsort((~hit).to(torch.int8), dim=1, stable=True)[:, :r_max]  # hits first
        valid = torch.arange(r_max, device=hit.device)[None, :] < counts[:, None]
        o = torch.gather(origins, 1, order[..., None].expand(-1, -1, 3))
        d = torch.gather(dirs, 1, order[..., None].expand(-1, -1, 3))
        t = torch.gather(depths, 1, order[..., None].expand(-1, -1, s))
        points = o[:, :, None, :] + d[:, :, None, :] * t[..., None]  # (P, r_max, S, 3)
        return RaySamples(points, t, order, valid, hit)


def dilate_masks(masks: torch.Tensor, radius: int) -> torch.Tensor:
    """Binary dilation of (B, 1, H, W) masks with a (2r+1)^2 square; returns bool (B, 1, H, W).

    Example:
        >>> m = torch.zeros(1, 1, 5, 5); m[0, 0, 2, 2] = 1
        >>> int(dilate_masks(m, 1).sum())
        9
    """
    if radius <= 0:
        return masks > 0.5
    k = 2 * radius + 1  # a square is a row then a column: two 1-D passes instead of one k x k
    rows = F.max_pool2d(masks.float(), (1, k), stride=1, padding=(0, radius))
    return F.max_pool2d(rows, (k, 1), stride=1, padding=(radius, 0)) > 0.5


def sample_pixels(
    masks: torch.Tensor,
    rays_per_image: int,
    focus_fraction: float,
    dilation: int,
    generator: torch.Generator | None = None,
    weighted: bool = True,
    region: torch.Tensor | None = None,
    edge: bool = False,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Draw pixels per image from a mixture of uniform and robot-focused sampling.

    A ``focus_fraction`` of the draws is uniform over the mask dilated by ``dilation`` pixels (the robot and its
    boundary), or with ``edge`` over the band within ``dilation`` pixels of the mask's edge (inside or out:
    where a silhouette's error is once its inside is learned); the rest is uniform over the image (or over
    ``region``). With ``weighted`` the returned weights are
    1 / (N p(i)), so that the weighted mean of per-pixel losses is an unbiased estimate of the full-image mean.

    Args:
        masks: (B, 1, H, W) binary masks.
        region: optional (H*W,) bool: restrict the uniform part (and the focus part) to these pixels
            (the centre-crop warm-up); weights are then 1.
    Returns:
        indices (B, R) long into the flattened H*W image, weights (B, R) float.

    Example:
        >>> idx, w = sample_pixels(torch.ones(2, 1, 4, 4), 8, 0.5, 1, torch.Generator().manual_seed(0))
        >>> idx.shape, w.shape
        (torch.Size([2, 8]), torch.Size([2, 8]))
    """
    b, _, h, w = masks.shape
    n = h * w
    focus = dilate_masks(masks, dilation)
    if edge:
        focus = focus & dilate_masks(1.0 - masks.float(), dilation)  # outside the mask's erosion
    focus = focus.reshape(b, n)
    if region is not None:
        focus = focus & region[None]
    n_focus = int(round(rays_per_image * focus_fraction))
    n_uniform = rays_per_image - n_focus
    focus_count = focus.sum(1)  # (B,)
    # Uniform part.
    if region is None:
        uni = torch.randint(0, n, (b, n_uniform), generator=generator, device=masks.device)
    else:
        region_idx = region.nonzero().squeeze(1)
        pick = torch.randint(0, region_idx.numel(), (b, n_uniform), generator=generator, device=masks.device)
        uni = region_idx[pick]
    # Focus part: uniform among each image's focus pixels (images without any fall back to uniform draws).
    if n_focus > 0:
        probs = focus.float()
        probs[focus_count == 0] = 1.0
        foc = torch.multinomial(probs, n_focus, replacement=True, generator=generator)
    else:
        foc = torch.empty(b, 0, dtype=torch.long, device=masks.device)
    idx = torch.cat([uni, foc], dim=1)
    if not weighted or region is not None:
        return idx, torch.ones(idx.shape, dtype=torch.float32, device=masks.device)
    frac_f = n_focus / rays_per_image
    frac_u = 1.0 - frac_f
    in_focus = torch.gather(focus, 1, idx).float()
    has_focus = (focus_count > 0).float()[:, None]
    p = frac_u / n + in_focus * has_focus * frac_f / focus_count.clamp_min(1)[:, None].float()
    p = torch.where(has_focus > 0, p, torch.full_like(p, 1.0 / n))
    return idx, 1.0 / (n * p)

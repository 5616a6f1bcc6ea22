"""Camera rays and the samplers that pick which rays and which depths the self-model evaluates."""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F


@dataclass(frozen=True)
class PinholeCamera:
    """A pinhole camera in the OpenGL convention (looks along its local -z, y up, x right).

    Attributes:
        position: (3,) camera centre in world coordinates, metres.
        rotation: (3, 3) camera-to-world rotation; columns are the camera's x, y, z axes in world frame.
        fx, fy, cx, cy: intrinsics in pixels; pixel (row i, column j) has its centre at (j + 0.5, i + 0.5).
        height, width: image size in pixels.
        near, far: the depth range along each ray, metres.
    """

    position: tuple[float, float, float]
    rotation: tuple[tuple[float, float, float], ...]
    fx: float
    fy: float
    cx: float
    cy: float
    height: int
    width: int
    near: float = 0.6
    far: float = 1.4

    @classmethod
    def look_at(
        cls,
        position,
        target,
        up,
        fovy_deg: float,
        height: int,
        width: int,
        near: float = 0.6,
        far: float = 1.4,
    ) -> PinholeCamera:
        pos = torch.as_tensor(position, dtype=torch.float64)
        forward = torch.as_tensor(target, dtype=torch.float64) - pos
        forward = forward / forward.norm()
        right = torch.linalg.cross(forward, torch.as_tensor(up, dtype=torch.float64))
        right = right / right.norm()
        true_up = torch.linalg.cross(right, forward)
        rot = torch.stack([right, true_up, -forward], dim=1)
        f = 0.5 * height / torch.tan(torch.deg2rad(torch.tensor(fovy_deg / 2, dtype=torch.float64)))
        return cls(
            position=tuple(pos.tolist()),
            rotation=tuple(tuple(r) for r in rot.tolist()),
            fx=float(f),
            fy=float(f),
            cx=width / 2,
            cy=height / 2,
            height=height,
            width=width,
            near=near,
            far=far,
        )

    def rays(self) -> tuple[torch.Tensor, torch.Tensor]:
        """All pixel rays, row-major.

        Returns:
            origins (H*W, 3) and unit directions (H*W, 3), float32, world frame.
        """
        i, j = torch.meshgrid(
            torch.arange(self.height, dtype=torch.float64),
            torch.arange(self.width, dtype=torch.float64),
            indexing="ij",
        )
        x = (j + 0.5 - self.cx) / self.fx
        y = -(i + 0.5 - self.cy) / self.fy
        dirs_cam = torch.stack([x, y, -torch.ones_like(x)], dim=-1).reshape(-1, 3)
        rot = torch.tensor(self.rotation, dtype=torch.float64)
        dirs = dirs_cam @ rot.T
        dirs = dirs / dirs.norm(dim=-1, keepdim=True)
        origins = torch.tensor(self.position, dtype=torch.float64).expand_as(dirs)
        return origins.float().contiguous(), dirs.float().contiguous()

    def project(self, points: torch.Tensor) -> torch.Tensor:
        """Project (N, 3) world points to (N, 2) pixel coordinates (column, row), continuous."""
        rot = torch.tensor(self.rotation, dtype=points.dtype)
        cam = (points - torch.tensor(self.position, dtype=points.dtype)) @ rot
        z = -cam[:, 2]
        col = self.fx * cam[:, 0] / z + self.cx
        row = -self.fy * cam[:, 1] / z + self.cy
        return torch.stack([col, row], dim=-1)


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

    Returns:
        t_near (R,), t_far (R,), hit (R,) bool. Where ``hit`` is False both t are ``near``.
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
    """
    bins = torch.arange(num_samples, dtype=t_near.dtype, device=t_near.device)
    shape = (*t_near.shape, num_samples)
    if jitter:
        u = torch.rand(shape, generator=generator, dtype=t_near.dtype, device=t_near.device)
    else:
        u = torch.full(shape, 0.5, dtype=t_near.dtype, device=t_near.device)
    frac = (bins + u) / num_samples
    return t_near[..., None] + (t_far - t_near)[..., None] * frac


def dilate_masks(masks: torch.Tensor, radius: int) -> torch.Tensor:
    """Binary dilation of (B, 1, H, W) masks with a (2r+1)^2 square."""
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
) -> tuple[torch.Tensor, torch.Tensor]:
    """Draw pixels per image from a mixture of uniform and robot-focused sampling.

    A ``focus_fraction`` of the draws is uniform over the mask dilated by ``dilation`` pixels (the robot and its
    boundary); the rest is uniform over the image (or over ``region``). With ``weighted`` the returned weights are
    1 / (N p(i)), so that the weighted mean of per-pixel losses is an unbiased estimate of the full-image mean.

    Args:
        masks: (B, 1, H, W) binary masks.
        region: optional (H*W,) bool: restrict the uniform part (and the focus part) to these pixels
            (the centre-crop warm-up); weights are then 1.
    Returns:
        indices (B, R) long into the flattened H*W image, weights (B, R) float.
    """
    b, _, h, w = masks.shape
    n = h * w
    focus = dilate_masks(masks, dilation).reshape(b, n)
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

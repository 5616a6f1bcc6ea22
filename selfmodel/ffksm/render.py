"""Silhouette renderers: accumulate the field's samples along each ray into a pixel value in [0, 1]."""

from __future__ import annotations

import torch
from torch import nn

from selfmodel.ffksm.field import FFKSMField
from selfmodel.ffksm.rays import sphere_segment, stratified_depths

DENSITY_ACTIVATIONS = {"relu": torch.relu, "softplus": torch.nn.functional.softplus}


def density(sigma: torch.Tensor, activation: str = "relu") -> torch.Tensor:
    """Non-negative density from the raw output: FFKSM's relu, or softplus, whose gradient never vanishes
    (a field whose density relu is inactive everywhere gets no gradient again: the all-black collapse)."""
    if activation not in DENSITY_ACTIVATIONS:
        raise ValueError(f"density activation must be one of {list(DENSITY_ACTIVATIONS)}, got {activation!r}")
    return DENSITY_ACTIVATIONS[activation](sigma)


def alpha_from_density(
    sigma: torch.Tensor, deltas: torch.Tensor | None = None, activation: str = "relu"
) -> torch.Tensor:
    """alpha = 1 - exp(-act(sigma) [* delta]) with act = relu (FFKSM) or softplus."""
    s = density(sigma, activation)
    if deltas is not None:
        s = s * deltas
    return 1.0 - torch.exp(-s)


def ffksm_composite(
    sigma: torch.Tensor,
    vis_logit: torch.Tensor,
    clamp: bool = True,
    activation: str = "relu",
    straight_through: bool = False,
) -> torch.Tensor:
    """FFKSM's renderer: pixel = sum over samples of alpha * visibility (clamped to [0, 1] by default).

    Args:
        sigma, vis_logit: (..., S) raw field outputs along each ray.
        straight_through: with ``clamp``, pass the gradient of the unclamped sum. The value is the clamped
            one, so a robot ray whose sum is already >= 1 has zero loss and no gradient (any chord length is
            right), while a background ray above 1 is still pushed down instead of being stuck at 1.
    Returns:
        (...,) silhouette values.
    """
    pixel = (alpha_from_density(sigma, activation=activation) * torch.sigmoid(vis_logit)).sum(-1)
    if not clamp:
        return pixel
    clamped = pixel.clamp(0.0, 1.0)
    return pixel + (clamped - pixel).detach() if straight_through else clamped


def nerf_composite(
    sigma: torch.Tensor, depths: torch.Tensor, density_scale: float = 100.0, activation: str = "relu"
) -> torch.Tensor:
    """NeRF-style opacity: sum of alpha_s * T_s with transmittance T_s = prod_{j<s} (1 - alpha_j).

    ``density_scale`` converts the field's density to per-metre units; the result is the ray's opacity in [0, 1].
    """
    deltas = torch.diff(depths, dim=-1, append=depths[..., -1:] + (depths[..., -1:] - depths[..., -2:-1]))
    alpha = alpha_from_density(sigma, deltas * density_scale, activation)
    trans = torch.cumprod(torch.cat([torch.ones_like(alpha[..., :1]), 1.0 - alpha[..., :-1] + 1e-10], -1), -1)
    return (alpha * trans).sum(-1)


class SilhouetteRenderer(nn.Module):
    """Renders silhouettes of the field for given poses and rays.

    Args:
        num_samples: depth samples per ray, spread over the part of the ray inside the workspace sphere.
        workspace_radius: radius of the sphere around the origin that holds every movable link.
        mode: ``ffksm`` (sum of alpha * visibility) or ``nerf`` (transmittance compositing).
        activation: density activation, ``relu`` (FFKSM) or ``softplus`` (never loses its gradient).
        train_clamp: how training renders saturate: ``none`` (the raw FFKSM sum, which asks every robot
            ray for a sum of exactly 1 whatever its chord through the body) or ``straight_through`` (the
            clamped value with the unclamped gradient; see :func:`ffksm_composite`).
    """

    def __init__(
        self,
        num_samples: int = 24,
        workspace_radius: float = 0.35,
        near: float = 0.6,
        far: float = 1.4,
        mode: str = "ffksm",
        clamp: bool = True,
        density_scale: float = 100.0,
        activation: str = "relu",
        train_clamp: str = "none",
    ) -> None:
        super().__init__()
        density(torch.zeros(1), activation)  # validates the name
        if train_clamp not in ("none", "straight_through"):
            raise ValueError(f"renderer train_clamp must be 'none' or 'straight_through', got {train_clamp!r}")
        self.train_clamp = train_clamp
        if mode not in ("ffksm", "nerf"):
            raise ValueError(f"renderer mode must be 'ffksm' or 'nerf', got {mode!r}")
        if num_samples < 2:
            raise ValueError(f"num_samples must be >= 2, got {num_samples}")
        self.num_samples = num_samples
        self.workspace_radius = workspace_radius
        self.near, self.far = near, far
        self.mode = mode
        self.clamp = clamp
        self.density_scale = density_scale
        self.activation = activation

    def forward(
        self,
        field: FFKSMField,
        q: torch.Tensor,
        origins: torch.Tensor,
        dirs: torch.Tensor,
        generator: torch.Generator | None = None,
        jitter: bool = True,
        clamp: bool | None = None,
        training: bool = False,
    ) -> torch.Tensor:
        """Render the rays of P poses.

        Args:
            q: (P, 4) joint angles.
            origins, dirs: (P, R, 3) rays of each pose.
            clamp: clamp FFKSM sums to [0, 1] (default: the renderer's ``clamp``).
            training: a training render, saturated as ``train_clamp`` says (``clamp`` is then ignored).
        Returns:
            (P, R) silhouette values; rays that miss the workspace sphere are 0 without evaluating the field.
        """
        centre = torch.zeros(3, dtype=origins.dtype, device=origins.device)
        t0, t1, hit = sphere_segment(origins, dirs, centre, self.workspace_radius, self.near, self.far)
        out = torch.zeros(hit.shape, dtype=origins.dtype, device=origins.device)
        if not hit.any():
            return out
        depths = stratified_depths(t0, t1, self.num_samples, generator=generator, jitter=jitter)  # (P, R, S)
        # Evaluate only rays that hit: pack them per pose up to the longest count, keeping the per-pose layout.
        counts = hit.sum(1)
        r_max = int(counts.max())
        order = torch.argsort((~hit).to(torch.int8), dim=1, stable=True)[:, :r_max]  # hits first
        valid = torch.arange(r_max, device=hit.device)[None, :] < counts[:, None]
        o = torch.gather(origins, 1, order[..., None].expand(-1, -1, 3))
        d = torch.gather(dirs, 1, order[..., None].expand(-1, -1, 3))
        t = torch.gather(depths, 1, order[..., None].expand(-1, -1, self.num_samples))
        points = o[:, :, None, :] + d[:, :, None, :] * t[..., None]  # (P, r_max, S, 3)
        p, _, s, _ = points.shape
        sigma, vis = field(points.reshape(p, r_max * s, 3), q)
        sigma = sigma.reshape(p, r_max, s)
        vis = vis.reshape(p, r_max, s)
        if self.mode == "ffksm":
            if training:
                clamp_now = straight = self.train_clamp == "straight_through"
            else:
                clamp_now, straight = (self.clamp if clamp is None else clamp), False
            pix = ffksm_composite(sigma, vis, clamp=clamp_now, activation=self.activation, straight_through=straight)
        else:
            pix = nerf_composite(sigma, t, self.density_scale, self.activation)
        pix = pix * valid
        out = out.scatter(1, order, pix)
        return torch.where(hit, out, torch.zeros_like(out))

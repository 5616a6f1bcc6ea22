"""Silhouette renderers: composite the field's samples along each ray into a pixel value in [0, 1].

The renderer only composites (as nerfstudio's renderers do): which rays and depths are sampled is
:mod:`selfmodel.ffksm.samplers`' job, evaluating the field at them the self-model's
(:meth:`selfmodel.ffksm.module.FFKSMModule.render_rays`).
"""

from __future__ import annotations

import torch
from torch import nn

DENSITY_ACTIVATIONS = {"relu": torch.relu, "softplus": torch.nn.functional.softplus}
RENDER_MODES = ("ffksm", "max", "nerf")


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


def max_composite(sigma: torch.Tensor, vis_logit: torch.Tensor, activation: str = "relu") -> torch.Tensor:
    """The silhouette as whether the ray meets the body: the largest alpha * visibility over its samples.

    Unlike FFKSM's sum, it does not grow with the number of samples that fall inside the body, so it stays the
    same function of the field however the samples are placed (``sampling=occupied`` packs them into the
    occupied cells), and only a body with alpha near 1 renders as robot.

    Args:
        sigma, vis_logit: (..., S) raw field outputs along each ray.
    Returns:
        (...,) silhouette values in [0, 1].

    Example:
        >>> max_composite(torch.tensor([[-1e4, 5.0, -1e4]]), torch.full((1, 3), 10.0), "softplus").round(decimals=3)
        tensor([0.9930])
    """
    return (alpha_from_density(sigma, activation=activation) * torch.sigmoid(vis_logit)).amax(-1)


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
    """Composites the field's raw outputs along each ray into a silhouette value.

    Args:
        mode: ``ffksm`` (sum of alpha * visibility), ``max`` (the largest of them: :func:`max_composite`) or
            ``nerf`` (transmittance compositing).
        clamp: clamp FFKSM sums to [0, 1] outside training.
        density_scale: per-metre density scale of the ``nerf`` mode.
        activation: density activation, ``relu`` (FFKSM) or ``softplus`` (never loses its gradient).
        train_clamp: how training renders saturate: ``none`` (the raw FFKSM sum, which asks every robot
            ray for a sum of exactly 1 whatever its chord through the body) or ``straight_through`` (the
            clamped value with the unclamped gradient; see :func:`ffksm_composite`).

    Example:
        >>> r = SilhouetteRenderer(activation="softplus")
        >>> r(torch.zeros(2, 8), torch.zeros(2, 8), torch.linspace(0.7, 1.3, 8).expand(2, 8)).shape
        torch.Size([2])
    """

    def __init__(
        self,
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
        if mode not in RENDER_MODES:
            raise ValueError(f"renderer mode must be one of {RENDER_MODES}, got {mode!r}")
        self.mode = mode
        self.clamp = clamp
        self.density_scale = density_scale
        self.activation = activation

    def forward(
        self,
        sigma: torch.Tensor,
        vis_logit: torch.Tensor,
        depths: torch.Tensor,
        clamp: bool | None = None,
        training: bool = False,
    ) -> torch.Tensor:
        """Composite samples.

        Args:
            sigma, vis_logit: (..., S) raw field outputs at the samples of each ray.
            depths: (..., S) the samples' depths along the ray, metres (used by ``nerf``).
            clamp: clamp FFKSM sums to [0, 1] (default: the renderer's ``clamp``).
            training: a training render, saturated as ``train_clamp`` says (``clamp`` is then ignored).
        Returns:
            (...,) silhouette values.
        """
        if self.mode == "nerf":
            return nerf_composite(sigma, depths, self.density_scale, self.activation)
        if self.mode == "max":
            return max_composite(sigma, vis_logit, self.activation)
        if training:
            clamp_now = straight = self.train_clamp == "straight_through"
        else:
            clamp_now, straight = (self.clamp if clamp is None else clamp), False
        return ffksm_composite(sigma, vis_logit, clamp=clamp_now, activation=self.activation, straight_through=straight)

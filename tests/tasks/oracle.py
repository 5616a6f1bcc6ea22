"""Perfect self-models with known answers, built from the simulated arm's geometry (sim/arm.xml)."""

from __future__ import annotations

import torch
from torch import nn

from selfmodel.ffksm.field import rotate_into_virtual_frame

# sim/arm.xml: joint2 0.10 above the shoulder, joint3 0.10 further, the tip 0.06 beyond joint3; links are
# 0.030 x 0.038 m boxes.
LINKS = (0.10, 0.10, 0.06)
HALF_X, HALF_Y = 0.015, 0.019


def _rot_y(v: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
    c, s = torch.cos(a), torch.sin(a)
    x, y, z = v.unbind(-1)
    return torch.stack([c * x + s * z, y, -s * x + c * z], -1)


def chain_virtual(q: torch.Tensor) -> list[tuple[torch.Tensor, torch.Tensor, float]]:
    """Per link (start (P, 3), unit axis (P, 3), length) in the frame joints 0 and 1 carry."""
    up = torch.zeros(len(q), 3, dtype=q.dtype)
    up[:, 2] = 1.0
    start = torch.zeros_like(up)
    out = []
    angle = torch.zeros(len(q), dtype=q.dtype)
    for k, length in enumerate(LINKS):
        if k:
            angle = angle + q[:, k + 1]
        axis = _rot_y(up, angle)
        out.append((start, axis, length))
        start = start + length * axis
    return out


def fk(q: torch.Tensor) -> torch.Tensor:
    """Differentiable end-effector tip (P, 3) of the intact arm at q (P, 4)."""
    start, axis, length = chain_virtual(q)[-1]
    tip = start + length * axis
    c0, s0 = torch.cos(q[:, 0]), torch.sin(q[:, 0])
    tip = _rot_y(tip, q[:, 1])
    x, y, z = tip.unbind(-1)
    return torch.stack([c0 * x - s0 * y, s0 * x + c0 * y, z], -1)


class OracleArmField(nn.Module):
    """The intact arm's links as a density field: sigma = sharpness * (signed depth inside the nearest box).

    Same interface as ``FFKSMField``: ``forward(points (P, N, 3), q (P, 4)) -> (sigma (P, N), vis (P, N))``.
    """

    virtual_frame_prior = True

    def __init__(self, sharpness: float = 2000.0) -> None:
        super().__init__()
        self.sharpness = sharpness

    def forward(self, points: torch.Tensor, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        p = rotate_into_virtual_frame(points, q)
        depth = torch.full(p.shape[:2], -1.0, dtype=p.dtype)
        for start, axis, length in chain_virtual(q):
            rel = p - start[:, None]
            t = (rel * axis[:, None]).sum(-1)
            side = torch.stack([axis[:, 2], torch.zeros_like(axis[:, 0]), -axis[:, 0]], -1)  # axis x y
            u = (rel * side[:, None]).sum(-1)
            inside = torch.stack([t, length - t, HALF_X - u.abs(), HALF_Y - p[..., 1].abs()], -1).amin(-1)
            depth = torch.maximum(depth, inside)
        return self.sharpness * depth, torch.full_like(depth, 10.0)


class BallField(nn.Module):
    """A ball of radius ``radius`` whose centre moves with q: c(q) = centre + scale * sin(q[:, :3])."""

    virtual_frame_prior = False

    def __init__(self, centre=(0.05, 0.02, 0.15), radius: float = 0.03, scale: float = 0.04) -> None:
        super().__init__()
        self.register_buffer("centre", torch.tensor(centre))
        self.radius, self.scale = radius, scale

    def centre_at(self, q: torch.Tensor) -> torch.Tensor:
        return self.centre + self.scale * torch.sin(q[:, :3])

    def forward(self, points: torch.Tensor, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        d = (points - self.centre_at(q)[:, None]).norm(dim=-1)
        sigma = 500.0 * (self.radius - d)
        return sigma, torch.zeros_like(sigma)


class SimulatorSelfModel(nn.Module):
    """A 'self-model' that renders the silhouettes of one simulated variant exactly (for damage tests)."""

    def __init__(self, simulator, pipeline: nn.Module) -> None:
        super().__init__()
        self.simulator = simulator
        self.pipeline = pipeline

    @torch.no_grad()
    def render_images(self, q: torch.Tensor) -> torch.Tensor:
        masks = [torch.from_numpy(self.simulator.render(qk.double().numpy()).robot_mask) for qk in q]
        return torch.stack(masks)[:, None].float()

"""Empty-space skipping: an occupancy grid of the field, in the field's own frame, for scoring and in training.

Most of a full render's (ray, sample) points lie where the trained field has no density: the workspace sphere
is much larger than the arm. With the virtual-frame prior the field's frame is the one two joints carry, so the
union of the arm's body over every pose is a small fixed region of that frame (the links moved by the other
joints sweep a slab, not the ball). :func:`occupancy_grid` finds it once from the trained field itself: the
share of a pixel a sample at every cell centre of a ``resolution``^3 grid over the workspace cube would add
(alpha * sigmoid(vis)), at ``len(q_ref)`` reference poses, maximised over the poses, thresholded and dilated by
``dilation`` cells (the dilation covers what lies between cell centres and between reference poses).
:class:`OccupancyGrid` then answers, per sample point, whether the field may be dense there; the renderer
evaluates the field only where it may, and sets the rest to zero density
(:meth:`selfmodel.ffksm.module.FFKSMModule.render_images`, ``occupancy=``).

What skipping changes: a skipped sample adds ``alpha * sigmoid(vis)`` to FFKSM's sum, so if the grid is right
the error of a pixel is at most ``num_samples * threshold``; in practice it is far smaller
(measured in ``bench/ffksm_scoring.py`` against the full render on every test pose). Without the virtual frame
the grid is in the world frame (the union of every pose's body there), which still skips the empty part of the
sphere, less of it. The grid is made from the field, not from the data, so it follows what the field renders
(floaters included) and scores are unchanged up to that bound.

**In training** (:class:`Occupancy`, ``model.module.occupancy``) the grid is remade every ``every`` steps
from the field as it is then, at the most recent training poses, as instant-NGP keeps its grid up to date. A
skipped sample has zero density and no gradient, which is safe where the target is 0 (it adds less than the
threshold, and if the field grows there the next grid keeps the cell and the loss pushes it down). With
``keep_robot_rays`` every sample of the rays whose target is robot is kept too, so that a part the grid has not
found can grow; it measured no better per step at 1.6x the cost, so the config leaves it off.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
import torch.nn.functional as F
from torch import nn

from selfmodel.base.checks import dataclass_settings
from selfmodel.config.schema import Bool, Int, Num, check_settings, setting
from selfmodel.ffksm.render import density


def cell_centres(radius: float, resolution: int) -> torch.Tensor:
    """Centres (R, R, R, 3) of a ``resolution``^3 grid over the cube [-radius, radius]^3, indexed [x, y, z].

    Example:
        >>> cell_centres(1.0, 2)[0, 0, 0].tolist()
        [-0.5, -0.5, -0.5]
    """
    if resolution < 1:
        raise ValueError(f"occupancy resolution must be >= 1, got {resolution}")
    c = (torch.arange(resolution, dtype=torch.float32) + 0.5) / resolution * 2 * radius - radius
    return torch.stack(torch.meshgrid(c, c, c, indexing="ij"), dim=-1)


def dilate_grid(occupied: torch.Tensor, cells: int) -> torch.Tensor:
    """Binary dilation of an (R, R, R) bool grid by a (2 cells + 1)^3 cube; returns (R, R, R) bool.

    Example:
        >>> g = torch.zeros(5, 5, 5, dtype=torch.bool); g[2, 2, 2] = True
        >>> int(dilate_grid(g, 1).sum())
        27
    """
    if cells <= 0:
        return occupied.clone()
    k = 2 * cells + 1
    return F.max_pool3d(occupied[None, None].float(), k, stride=1, padding=cells)[0, 0] > 0.5


@dataclass(frozen=True)
class ScoringOccupancy:
    """How scoring skips empty space (``model.module.occupancy.scoring``): one grid of the trained field, made
    once at ``poses`` test poses spread through the split (:func:`occupancy_grid`'s ``resolution``,
    ``threshold``, ``dilation``). ``enabled`` false: every sample is evaluated."""

    enabled: bool = setting(True, Bool())
    poses: int = setting(128, Int(1))
    resolution: int = setting(32, Int(1))
    threshold: float = setting(1e-4, Num(0))
    dilation: int = setting(1, Int(0))

    def __post_init__(self) -> None:
        check_settings(self, "model.module.occupancy.scoring")


@dataclass(frozen=True)
class Occupancy:
    """How the self-model skips empty space (``model.module.occupancy``; see the module docstring).

    Attributes:
        enabled: in training, skip samples in empty cells after ``start`` steps (false: every sample, as FFKSM).
        start: first step that skips (None: the end of the warm-up, set by the module).
        every: steps between two grids of the field.
        poses: the grid is the union over this many most recent training poses.
        resolution, threshold, dilation: as :func:`occupancy_grid`.
        keep_robot_rays: keep every sample of rays whose target is robot.
        scoring: the grid scoring uses (:class:`ScoringOccupancy`; a mapping of its fields).
    """

    enabled: bool = setting(False, Bool())
    start: int | None = setting(None, Int(0, null=True))
    every: int = setting(50, Int(1))
    poses: int = setting(64, Int(1))
    resolution: int = setting(24, Int(2))
    threshold: float = setting(1e-3, Num(0, 1, hi_open=True))
    dilation: int = setting(1, Int(0))
    keep_robot_rays: bool = setting(True, Bool())
    scoring: ScoringOccupancy = field(default_factory=ScoringOccupancy)

    def __post_init__(self) -> None:
        check_settings(self, "model.module.occupancy")
        if not isinstance(self.scoring, ScoringOccupancy):
            given = dataclass_settings(ScoringOccupancy, self.scoring, "model.module.occupancy.scoring",
                                       "a scoring occupancy setting")
            object.__setattr__(self, "scoring", ScoringOccupancy(**given))


class OccupancyGrid(nn.Module):
    """Where the field may be dense: a (R, R, R) bool grid over the cube [-radius, radius]^3 of the field's frame.

    Args:
        occupied: (R, R, R) bool, indexed [x, y, z] (as :func:`cell_centres`).
        radius: half the cube's side, metres (the workspace sphere's radius).

    Example:
        >>> g = OccupancyGrid(torch.zeros(4, 4, 4, dtype=torch.bool), 1.0)
        >>> g(torch.zeros(2, 3)).tolist(), g(torch.full((1, 3), 5.0)).tolist()
        ([False, False], [True])
    """

    def __init__(self, occupied: torch.Tensor, radius: float) -> None:
        super().__init__()
        if occupied.ndim != 3 or len(set(occupied.shape)) != 1:
            raise ValueError(f"an occupancy grid is (R, R, R), got {tuple(occupied.shape)}")
        self.register_buffer("occupied", occupied.bool())
        # Looked up in a copy with a ring of occupied cells around it: a point outside the cube clamps into
        # the ring (never skipped) with one clamp instead of a bounds test per point.
        self.register_buffer("_padded", F.pad(occupied.bool(), (1, 1, 1, 1, 1, 1), value=True).flatten(),
                             persistent=False)
        self.radius = float(radius)

    @property
    def resolution(self) -> int:
        return int(self.occupied.shape[0])

    @property
    def fraction(self) -> float:
        """Share of the grid's cells that may be dense."""
        return float(self.occupied.float().mean())

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        """Whether the field may be dense at ``points`` (..., 3) of its own frame; (...,) bool. Points outside
        the cube count as occupied (never skipped)."""
        r = self.resolution
        # cell index + 1 in the padded grid; floor via the shift keeps it >= 0 before the cast
        cell = ((points + self.radius) * (r / (2 * self.radius)) + 1.0).clamp_(0.0, r + 1.0).long()
        p = r + 2
        return self._padded[(cell[..., 0] * p + cell[..., 1]) * p + cell[..., 2]]


@torch.no_grad()
def reference_poses(q: torch.Tensor, n: int) -> torch.Tensor:
    """``n`` poses spread evenly through ``q`` (N, J) (all of them when N <= n): the poses an occupancy grid
    of the field is made at (:func:`selfmodel.ffksm.occupancy.occupancy_grid`).

    Example:
        >>> reference_poses(torch.arange(10.0)[:, None], 3)[:, 0].tolist()
        [0.0, 4.0, 9.0]
    """
    if n < 1:
        raise ValueError(f"model.module.occupancy.scoring.poses must be >= 1, got {n}")
    if len(q) <= n:
        return q
    return q[torch.linspace(0, len(q) - 1, n).round().long()]


def occupancy_grid(
    field: nn.Module,
    q_ref: torch.Tensor,
    radius: float,
    resolution: int = 32,
    threshold: float = 1e-3,
    dilation: int = 1,
    activation: str = "softplus",
    chunk_points: int = 400_000,
    visibility: bool = True,
) -> OccupancyGrid:
    """The occupancy grid of a trained ``field`` (see the module docstring).

    Args:
        field: an :class:`~selfmodel.ffksm.field.FFKSMField` (``forward(points, q)`` on world points (P, N, 3),
            ``to_world(points, q)`` from its own frame).
        q_ref: (K, J) reference poses, radians (e.g. an even subset of the poses to be scored).
        radius: the workspace sphere's radius, metres; cells wholly outside it are never sampled (empty).
        threshold: a cell is dense where a sample's share of FFKSM's pixel sum, alpha * sigmoid(vis) with
            alpha = 1 - exp(-act(sigma)), is >= threshold at its centre for any reference pose (act: the
            renderer's density ``activation``); with ``visibility`` False (NeRF compositing, which has no
            visibility) where alpha is.
        dilation: cells added around every dense cell.
    Returns:
        An :class:`OccupancyGrid` of ``resolution``^3 cells.

    Example:
        >>> from selfmodel.ffksm.field import FFKSMField
        >>> g = occupancy_grid(FFKSMField(width=8, num_frequencies=2), torch.zeros(2, 4), 0.35, resolution=4)
        >>> g.occupied.shape
        torch.Size([4, 4, 4])
    """
    if len(q_ref) == 0:
        raise ValueError("occupancy_grid needs at least one reference pose")
    centres = cell_centres(radius, resolution).to(q_ref.device)
    half_diag = radius / resolution * 3**0.5
    in_ball = centres.norm(dim=-1) <= radius + half_diag
    pts = centres[in_ball]  # (N, 3)
    peak = torch.zeros(len(pts), device=q_ref.device)
    per_call = max(1, chunk_points // max(1, len(pts)))  # poses per field call
    for k in range(0, len(q_ref), per_call):
        q = q_ref[k : k + per_call]
        world = field.to_world(pts, q)  # (P, N, 3)
        sigma, vis = field(world, q)
        share = 1.0 - torch.exp(-density(sigma, activation))
        if visibility:
            share = share * torch.sigmoid(vis)
        peak = torch.maximum(peak, share.amax(0))
    occupied = torch.zeros(centres.shape[:3], dtype=torch.bool, device=q_ref.device)
    occupied[in_ball] = peak >= threshold
    return OccupancyGrid(dilate_grid(occupied, dilation), radius)

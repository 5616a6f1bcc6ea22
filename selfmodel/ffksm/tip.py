"""The end-effector of a free-form self-model: the tip of its kinematic chain, found from the field alone.

Why: "the occupied point farthest from the shoulder" is centimetres from the tip whenever the last link points
sideways or back (its wrist is then the farthest point), even on a perfect field of the arm. A self-model knows
more than its body at one pose: it knows how the body changes with each joint. This module reads the chain's
geometry out of that, with no kinematics given:

1. **What moves with a joint.** The body at ``q`` (grid points where alpha > threshold) and at a few other values
   of joint j (``offsets`` about ``q_j``, kept inside its limits). Points in the body at every one of them (the
   rest of the arm and the hub about the joint's axis) stay; the rest of each body is the part that joint j
   carries.
2. **The joint's axis.** That part's centroid at each value of ``q_j`` is a rigid image of the same part, so the
   centroids lie on a circle about the axis, turned by the angles that were asked for: a plane fit gives the
   axis, a circle fit its pivot, and the turn between the centroids must match the angles (else it is no
   revolute joint about one axis: a prismatic joint, a roll of a symmetric flange that moves almost nothing).
3. **The tip.** From the last joint whose axis this finds (joints are taken from the last entry of ``q`` back: q's
   order is the chain's), along the direction from the pivot to what it carries, the far end of that part:
   the centre of the cap of points that reach farthest along the direction, refined on a finer grid about it.
   That is the far face of the last link's bounding box along the direction from its joint, where the
   simulator puts a robot file's end-effector (``sim.robot``) and the project's arm has its ``ee_tip``.

The axes of every joint at ``q`` also give the chain's spatial screw axes there, so the tip's motion for any
change of the joints (:func:`turn_chain`, the product of exponentials of a serial chain of revolute joints): the
trajectory task moves the arm with it (``selfmodel.tasks.trajectory``).

Example:
    >>> occ = field_occupancy(module.field, "softplus", 0.5)  # doctest: +SKIP
    >>> est = chain_tip(occ, q, voxel_grid(0.3, 48), 0.3 / 24, limits)  # doctest: +SKIP
    >>> est.tip, est.joint  # doctest: +SKIP
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import torch
from scipy import ndimage

from selfmodel.ffksm.occupancy import OccupancyGrid
from selfmodel.ffksm.render import alpha_from_density

#: (points (N, 3) world, q (P, J)) -> (P, N) bool: where the self-model's body is at each pose
OccupancyFn = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]

TIP_OFFSETS = (-1.5, -1.0, -0.5, 0.5, 1.0, 1.5)  # radians about q_j: the joint's other values for the tip


def field_occupancy(field, activation: str, threshold: float, grid: OccupancyGrid | None = None,
                    chunk_points: int = 400_000) -> OccupancyFn:
    """The body of an :class:`~selfmodel.ffksm.field.FFKSMField` as an :data:`OccupancyFn`: alpha = 1 -
    exp(-act(sigma)) > ``threshold``. With ``grid`` (an occupancy grid of this field,
    :mod:`selfmodel.ffksm.occupancy`) only points in its occupied cells are evaluated; the rest are empty."""

    @torch.no_grad()
    def occupied(points: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
        p, n = len(q), len(points)
        out = torch.zeros(p, n, dtype=torch.bool, device=points.device)
        per_call = max(1, chunk_points // max(1, n))
        for s in range(0, p, per_call):
            qs = q[s : s + per_call]
            frame = field.query_points(points[None].expand(len(qs), -1, -1), qs)
            keep = torch.ones(frame.shape[:2], dtype=torch.bool, device=points.device) if grid is None \
                else grid(frame)
            pose, col = keep.nonzero(as_tuple=True)
            for c in range(0, len(pose), chunk_points):
                pc, cc = pose[c : c + chunk_points], col[c : c + chunk_points]
                if pc.numel() == 0:
                    continue
                first = int(pc[0])  # forward_points wants its poses as rows of q from 0
                sigma, _ = field.forward_points(frame[pc, cc], pc - first, qs[first : int(pc[-1]) + 1])
                out[s + pc, cc] = alpha_from_density(sigma, activation=activation) > threshold
        return out

    return occupied


@dataclass(frozen=True)
class JointAxis:
    """A revolute joint's spatial axis at one pose: a positive turn of the joint turns what it carries
    right-handedly about ``direction`` (3,) through ``pivot`` (3,), metres. ``radius``: how far the centroid
    of what it carries lies from the axis; ``angle_error``: rms radians between the centroids' turns and the
    joint's; ``moving_points``: grid points of the body it carries at the pose."""

    pivot: torch.Tensor
    direction: torch.Tensor
    radius: float
    angle_error: float
    moving_points: int


@dataclass(frozen=True)
class TipEstimate:
    """``tip`` (3,) metres; ``joint``: the joint whose axis placed it (None: no joint's axis was found and the
    tip is the occupied point farthest from the origin); ``axis``: that joint's :class:`JointAxis`."""

    tip: torch.Tensor
    joint: int | None
    axis: JointAxis | None


def joint_values(q: torch.Tensor, joint: int, offsets: Sequence[float], limits: torch.Tensor) -> torch.Tensor:
    """Other values of ``q[joint]``: ``q[joint] + offsets`` clipped into ``limits[joint]`` (lo, hi), those that
    land within 0.05 rad of ``q[joint]`` or of one already kept dropped. Returns (K,) radians.

    Example:
        >>> joint_values(torch.tensor([0.0, 1.4]), 1, (-0.5, 0.5), torch.tensor([[-1.0, 1.0], [-1.5, 1.5]]))
        tensor([0.9000, 1.5000])
    """
    lo, hi = float(limits[joint, 0]), float(limits[joint, 1])
    now = float(q[joint])
    kept: list[float] = []
    for off in offsets:
        v = min(max(now + float(off), lo), hi)
        if abs(v - now) >= 0.05 and all(abs(v - k) >= 0.05 for k in kept):
            kept.append(v)
    return torch.tensor(kept, dtype=q.dtype)


def fit_joint_axis(centroids: torch.Tensor, turns: torch.Tensor, max_angle_error: float = 0.35) -> JointAxis | None:
    """The revolute axis that carries ``centroids[0]`` to each ``centroids[k]`` (M, 3) by ``turns[k]`` (M,)
    radians (``turns[0]`` = 0), or None when no such axis fits (fewer than 3 centroids, collinear ones, or
    turns that differ from the asked ones by more than ``max_angle_error`` rms).

    Example:
        >>> a = torch.tensor([0.0, 0.5, 1.0])
        >>> c = torch.stack([torch.cos(a), torch.sin(a), torch.zeros(3)], 1) * 0.1 + torch.tensor([0.0, 0, 0.2])
        >>> fit = fit_joint_axis(c, a)
        >>> [round(v, 3) for v in fit.pivot.tolist()], [round(v, 3) for v in fit.direction.tolist()]
        ([0.0, 0.0, 0.2], [0.0, 0.0, 1.0])
    """
    if len(centroids) < 3:
        return None
    c = centroids.double()
    mean = c.mean(0)
    _, sing, vh = torch.linalg.svd(c - mean)
    if float(sing[1]) < 1e-4 * max(float(sing[0]), 1e-12):  # on a line: a translation, not a turn
        return None
    u, v, normal = vh[0], vh[1], vh[2]
    xy = torch.stack([(c - mean) @ u, (c - mean) @ v], 1)
    a = torch.cat([2 * xy, torch.ones(len(xy), 1, dtype=xy.dtype)], 1)
    sol = torch.linalg.lstsq(a, (xy**2).sum(1, keepdim=True)).solution[:, 0]
    centre2 = sol[:2]
    radius = math.sqrt(max(float(sol[2] + (centre2**2).sum()), 0.0))
    pivot = mean + centre2[0] * u + centre2[1] * v
    rel = c - pivot
    turned = torch.linalg.cross(rel[:1].expand_as(rel), rel)
    sense = float(((turned @ normal) * turns.double()).sum())
    direction = normal if sense >= 0 else -normal
    # The turn of each centroid about the axis, against the joint's.
    x0 = rel[0] - (rel[0] @ direction) * direction
    y0 = torch.linalg.cross(direction, x0)
    angle = torch.atan2(rel @ y0, rel @ x0)
    err = float(((angle - turns.double()) ** 2).mean().sqrt())
    if not math.isfinite(err) or err > max_angle_error:
        return None
    return JointAxis(pivot.to(centroids.dtype), direction.to(centroids.dtype), radius, err, 0)


def moving_parts(body: torch.Tensor, others: torch.Tensor, share: float = 0.5) -> torch.Tensor:
    """(K + 1, N) bool: the body at the pose (``body`` (N,)) and at K other values of one joint (``others``
    (K, N)), each without the points that are in at least ``share`` of them (what that joint does not move:
    the rest of the arm, the hub about its axis). A share rather than all of them: a learned body's parts that
    the joint does not move still come and go a little between its values.

    Example:
        >>> body = torch.tensor([True, True, False]); others = torch.tensor([[True, False, True], [True, False, False]])
        >>> moving_parts(body, others).tolist()
        [[False, True, False], [False, False, True], [False, False, False]]
    """
    every = torch.cat([body[None], others])
    stays = every.float().mean(0) >= share
    return every & ~stays


def joint_axis(occupancy: OccupancyFn, q: torch.Tensor, joint: int, points: torch.Tensor, limits: torch.Tensor,
               offsets: Sequence[float] = TIP_OFFSETS, body: torch.Tensor | None = None, min_points: int = 4,
               min_radius: float = 0.0, distal_passes: int = 2) -> tuple[JointAxis | None, torch.Tensor | None]:
    """The axis of ``joint`` at pose ``q`` (J,) from the body on ``points`` (N, 3) (step 2 of the module
    docstring), and the (N,) bool part of the body at ``q`` the joint moves; (None, None) where none fits.
    ``body``: the (N,) body at ``q`` if already known."""
    values = joint_values(q, joint, offsets, limits)
    if len(values) < 2:
        return None, None
    if body is None:
        body = occupancy(points, q[None])[0]
    poses = q[None].repeat(len(values), 1)
    poses[:, joint] = values
    parts = moving_parts(body, occupancy(points, poses))
    counts = parts.sum(1)
    if int(counts.min()) < min_points:
        return None, None
    turns = torch.cat([torch.zeros(1, dtype=values.dtype), values - q[joint]])
    fit = fit_joint_axis(_centroids(parts, points), turns)
    for _ in range(distal_passes):
        if fit is None:
            break
        # Only the distal half of what moves: near the joint, what the joint carries overlaps what it does
        # not (a servo housing), and the overlap differs with the angle, so the near part is no rigid image.
        dist = (points - fit.pivot).norm(dim=1)
        reach = float(dist[parts[0]].max())
        distal = parts & (dist > 0.5 * reach)[None]
        if int(distal.sum(1).min()) < min_points:
            break
        fit = fit_joint_axis(_centroids(distal, points), turns)
    if fit is None or fit.radius < min_radius:
        return None, None
    return JointAxis(fit.pivot, fit.direction, fit.radius, fit.angle_error, int(counts[0])), parts[0]


def _centroids(parts: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """(K, 3) centroids of the (K, N) bool subsets of ``points`` (N, 3)."""
    counts = parts.sum(1, keepdim=True).clamp_min(1).to(points.dtype)
    return (parts.to(points.dtype) @ points) / counts


def largest_component(points: torch.Tensor, spacing: float) -> torch.Tensor:
    """The largest 26-connected piece of ``points`` (M, 3), points of a grid of ``spacing``: what a joint carries
    is one rigid piece, while a learned field's specks that flicker with the joint elsewhere (at the base, the
    shoulder) are apart from it.

    Example:
        >>> pts = torch.tensor([[0.0, 0, 0], [0.1, 0, 0], [0.2, 0, 0], [0.9, 0, 0]])
        >>> largest_component(pts, 0.1).tolist()
        [[0.0, 0.0, 0.0], [0.10000000149011612, 0.0, 0.0], [0.20000000298023224, 0.0, 0.0]]
    """
    if len(points) < 2:
        return points
    cells = torch.round((points - points.min(0).values) / spacing).long().numpy()
    volume = np.zeros(cells.max(0) + 1, dtype=bool)
    volume[tuple(cells.T)] = True
    labels, n = ndimage.label(volume, structure=np.ones((3, 3, 3), dtype=bool))
    if n <= 1:
        return points
    of_point = labels[tuple(cells.T)]
    largest = np.bincount(of_point)[1:].argmax() + 1
    return points[torch.from_numpy(of_point == largest)]


def _cap(points: torch.Tensor, pivot: torch.Tensor, direction: torch.Tensor, depth: float) -> torch.Tensor:
    """The centre of the cap of ``points`` (M, 3) within ``depth`` of their farthest reach along
    ``direction`` from ``pivot``, put at that reach."""
    reach = (points - pivot) @ direction
    far = float(reach.max())
    centre = points[reach >= far - depth].mean(0)
    return centre + (far - float((centre - pivot) @ direction)) * direction


def chain_tip(occupancy: OccupancyFn, q: torch.Tensor, points: torch.Tensor, spacing: float, limits: torch.Tensor,
              offsets: Sequence[float] = TIP_OFFSETS, min_points: int = 8, refine: int = 4,
              axes: Sequence[tuple[JointAxis | None, torch.Tensor | None]] | None = None, zoom: int = 4,
              first_joint: int = 0) -> TipEstimate:
    """The tip of the chain at pose ``q`` (J,) (see the module docstring).

    Args:
        occupancy: the self-model's body (:func:`field_occupancy`).
        points: (N, 3) a grid of ``spacing`` m over the workspace (``selfmodel.metrics.shape.voxel_grid``).
        limits: (J, 2) each joint's range, radians (the perturbed values stay inside it).
        offsets: the other values of a joint, radians about ``q_j``.
        min_points: the fewest grid points a joint must move to place the tip (fewer: the joint before).
        refine: the cap is found again on a grid ``refine`` times finer within 2 coarse cells of it.
        axes: every joint's (axis, what it moves) at ``q`` when already found (:func:`chain_axes`).
        zoom: when the tip comes from a joint before the last, the joints after it are looked for again on a
            grid ``zoom`` times finer over where their parts go as they turn (1: not): a long arm's wrist and
            flange are a few cells of a grid over its whole workspace, too few to show their joints' turns.
        first_joint: the earliest joint the tip may come from (with a ``points`` set that is no workspace grid,
            e.g. the zoomed one, the joints before it cannot be told).
    """
    body = occupancy(points, q[None])[0]
    if not bool(body.any()):
        return TipEstimate(torch.zeros(3, dtype=points.dtype), None, None)
    for j in reversed(range(first_joint, len(q))):
        if axes is None:
            axis, moving = joint_axis(occupancy, q, j, points, limits, offsets, body, min_points, 2.0 * spacing)
        else:
            axis, moving = axes[j]
        if axis is None or axis.moving_points < min_points or axis.radius < 2.0 * spacing:
            continue
        carried = largest_component(points[moving], spacing)
        if zoom > 1 and j < len(q) - 1:
            reach = _swept(occupancy, q, points, body, limits, offsets, range(j + 1, len(q)), carried)
            finer = _zoomed_tip(occupancy, q, reach, spacing, limits, offsets, min_points, refine, j + 1, zoom)
            if finer is not None:
                return finer
        # towards the distal half of what the joint carries: near the joint the part is cut by what stays
        dist = (carried - axis.pivot).norm(dim=1)
        direction = carried[dist >= 0.5 * float(dist.max())].mean(0) - axis.pivot
        direction = direction - (direction @ axis.direction) * axis.direction
        if float(direction.norm()) < spacing:
            continue
        direction = direction / direction.norm()
        tip = _cap(carried, axis.pivot, direction, 1.5 * spacing)
        if refine > 1:
            tip = _refined_cap(occupancy, q, j, tip, axis, direction, spacing, limits, offsets, refine)
        return TipEstimate(tip, j, axis)
    if first_joint > 0:
        return TipEstimate(torch.zeros(3, dtype=points.dtype), None, None)
    pts = points[body]
    return TipEstimate(pts[pts.norm(dim=1).argmax()], None, None)


ZOOM_MAX_POINTS = 60_000  # the zoomed grid's size at most (its spacing grows to stay within it)


def _swept(occupancy: OccupancyFn, q: torch.Tensor, points: torch.Tensor, body: torch.Tensor, limits: torch.Tensor,
           offsets: Sequence[float], joints: range, carried: torch.Tensor) -> torch.Tensor:
    """``carried`` (M, 3) and the points of ``points`` that ``joints`` move the body through at their other
    values (each alone): where the parts of those joints are while the tip's search turns them."""
    swept = [carried]
    for k in joints:
        values = joint_values(q, k, offsets, limits)
        if len(values) < 2:
            continue
        poses = q[None].repeat(len(values), 1)
        poses[:, k] = values
        swept.append(points[moving_parts(body, occupancy(points, poses)).any(0)])
    return torch.cat(swept)


def _zoomed_tip(occupancy: OccupancyFn, q: torch.Tensor, region: torch.Tensor, spacing: float,
                limits: torch.Tensor, offsets: Sequence[float], min_points: int, refine: int, first_joint: int,
                zoom: int) -> TipEstimate | None:
    """:func:`chain_tip` from the joints from ``first_joint`` on, on a grid ``zoom`` times finer over the box of
    ``region`` (points of the grid of ``spacing``: where those joints' parts go, :func:`_swept`) and two coarse
    cells about it; None where none of those joints shows on it either."""
    lo = region.min(0).values - 2 * spacing
    hi = region.max(0).values + 2 * spacing
    volume = float(torch.prod(hi - lo))
    fine = max(spacing / zoom, (volume / ZOOM_MAX_POINTS) ** (1 / 3))
    if fine >= spacing:
        return None
    axes = [torch.arange(float(a), float(b) + fine / 2, fine, dtype=region.dtype) for a, b in zip(lo, hi, strict=True)]
    grid = torch.stack(torch.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    est = chain_tip(occupancy, q, grid, fine, limits, offsets, min_points, refine, zoom=1,
                    first_joint=first_joint)
    return est if est.joint is not None else None


def _refined_cap(occupancy: OccupancyFn, q: torch.Tensor, joint: int, tip: torch.Tensor, axis: JointAxis,
                 direction: torch.Tensor, spacing: float, limits: torch.Tensor, offsets: Sequence[float],
                 refine: int) -> torch.Tensor:
    """The cap of :func:`chain_tip` again on a grid ``refine`` times finer about the coarse ``tip``, with what
    the joint moves decided on that grid too; the coarse tip where the fine grid finds none of it."""
    h = spacing / refine
    n = 2 * refine
    c = torch.arange(-n, n + 1, dtype=tip.dtype) * h
    x, y, z = torch.meshgrid(c, c, c, indexing="ij")
    fine = tip + torch.stack([x, y, z], -1).reshape(-1, 3)
    values = joint_values(q, joint, offsets, limits)
    poses = q[None].repeat(len(values), 1)
    poses[:, joint] = values
    occ = occupancy(fine, torch.cat([q[None], poses]))
    moving = moving_parts(occ[0], occ[1:])[0]
    if int(moving.sum()) == 0:
        return tip
    return _cap(fine[moving], axis.pivot, direction, 1.5 * h)


def chain_axes(occupancy: OccupancyFn, q: torch.Tensor, points: torch.Tensor, spacing: float,
               limits: torch.Tensor, offsets: Sequence[float] = TIP_OFFSETS,
               body: torch.Tensor | None = None) -> list[tuple[JointAxis | None, torch.Tensor | None]]:
    """Every joint's (axis, the (N,) bool part of the body it moves) at pose ``q`` (J,), (None, None) where
    no axis fits (that joint is then taken not to move the tip)."""
    if body is None:
        body = occupancy(points, q[None])[0]
    return [joint_axis(occupancy, q, j, points, limits, offsets, body, 4, spacing) for j in range(len(q))]


def rotate_about(points: torch.Tensor, pivot: torch.Tensor, direction: torch.Tensor,
                 angle: torch.Tensor) -> torch.Tensor:
    """Points (..., 3) turned by ``angle`` (scalar tensor, radians) about the axis through ``pivot`` along the
    unit ``direction`` (Rodrigues; differentiable in ``angle``)."""
    rel = points - pivot
    c, s = torch.cos(angle), torch.sin(angle)
    k = direction.expand_as(rel)
    turned = rel * c + torch.linalg.cross(k, rel) * s + k * (rel * k).sum(-1, keepdim=True) * (1 - c)
    return turned + pivot


def turn_chain(tip: torch.Tensor, axes: Sequence[JointAxis | None], delta: torch.Tensor) -> torch.Tensor:
    """Where the tip (3,) goes when the joints change by ``delta`` (..., J) from the pose the ``axes`` were
    found at: the product of exponentials of a serial chain, the last joint's turn applied first (exact for a
    rigid chain whose axes are exact; joints without an axis do not move it). Returns (..., 3).

    Example:
        >>> ax = JointAxis(torch.zeros(3), torch.tensor([0.0, 0.0, 1.0]), 0.1, 0.0, 10)
        >>> turn_chain(torch.tensor([0.1, 0.0, 0.0]), [ax], torch.tensor([math.pi / 2])).round(decimals=6) + 0.0
        tensor([0.0000, 0.1000, 0.0000])
    """
    out = tip.expand(*delta.shape[:-1], 3)
    for j in reversed(range(delta.shape[-1])):
        ax = axes[j]
        if ax is None:
            continue
        out = rotate_about(out, ax.pivot, ax.direction, delta[..., j : j + 1])
    return out

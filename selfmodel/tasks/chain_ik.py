"""Trajectory following with the tip of the chain (``selfmodel.ffksm.tip``): inverse kinematics through the
self-model's own axes.

At a pose q the self-model's field gives the tip of the chain and every joint's spatial axis
(:func:`~selfmodel.ffksm.tip.chain_axes`). Those axes are a kinematic model of the arm about q: the tip after a
change ``delta`` of the joints is the product of exponentials of the chain (:func:`~selfmodel.ffksm.tip.turn_chain`),
exact for a rigid serial chain whose axes are exact. Each waypoint solves that model for the target (Adam on
``delta``, within the joint limits, with a small pull towards the rest pose for the arm's redundancy), moves
there, and finds the tip and axes again from the field (``relinearize`` times, or until the self-model believes
the tip within ``tolerance`` of the target); what a wrong field gets wrong is thus corrected by the field itself,
not by the local model. Scored by where the simulated arm's true end-effector goes, as
:func:`~selfmodel.tasks.trajectory.follow_trajectory` is.
"""

from __future__ import annotations

import torch

from selfmodel.ffksm.tip import OccupancyFn, chain_axes, chain_tip, field_occupancy, turn_chain
from selfmodel.metrics.shape import voxel_grid
from selfmodel.tasks.trajectory import check_reachable, joint_bounds, score_poses, straight_reach


class ChainEndEffector:
    """The tip of the chain and the chain's axes of a self-model, at any pose.

    Args:
        occupancy: the self-model's body (:func:`selfmodel.ffksm.tip.field_occupancy`).
        radius: the workspace radius, metres (the grid covers its cube).
        resolution: grid cells across the workspace.
        limits: (J, 2) joint limits, radians.

    Example:
        >>> ee = ChainEndEffector.of_field(module.field, 0.3, limits)  # doctest: +SKIP
        >>> tip, axes = ee.locate(q)  # doctest: +SKIP
    """

    def __init__(self, occupancy: OccupancyFn, radius: float, limits: torch.Tensor, resolution: int = 48) -> None:
        if isinstance(resolution, bool) or not isinstance(resolution, int) or resolution < 8:
            raise ValueError(f"estimate.resolution must be an int >= 8, got {resolution!r}")
        self.occupancy = occupancy
        grid = voxel_grid(float(radius), resolution)
        self.points = grid[grid.norm(dim=1) <= float(radius) * (1 + 2 / resolution)]
        self.spacing = 2 * float(radius) / resolution
        self.limits = torch.as_tensor(limits, dtype=torch.float32)

    @classmethod
    def of_field(cls, field, radius: float, limits: torch.Tensor, activation: str = "softplus",
                 threshold: float = 0.5, resolution: int = 48) -> ChainEndEffector:
        """The chain of an :class:`~selfmodel.ffksm.field.FFKSMField` (body: alpha > ``threshold``)."""
        return cls(field_occupancy(field, activation, threshold), radius, limits, resolution)

    def locate(self, q: torch.Tensor) -> tuple[torch.Tensor, list]:
        """The tip (3,) and every joint's :class:`~selfmodel.ffksm.tip.JointAxis` (or None) at pose ``q`` (J,)."""
        q = q.detach().float()
        body = self.occupancy(self.points, q[None])[0]
        found = chain_axes(self.occupancy, q, self.points, self.spacing, self.limits, body=body)
        # zoom=1: the local chain model turns this tip about these axes, so both come from the same grid
        est = chain_tip(self.occupancy, q, self.points, self.spacing, self.limits, axes=found, zoom=1)
        return est.tip, [axis for axis, _ in found]


def solve_local(tip: torch.Tensor, axes: list, q: torch.Tensor, target: torch.Tensor, lo: torch.Tensor,
                hi: torch.Tensor, rest: torch.Tensor, rest_weight: float, steps: int = 150,
                lr: float = 0.05) -> tuple[torch.Tensor, torch.Tensor]:
    """The pose near ``q`` (J,) whose tip under the local chain model (``tip``, ``axes`` found at ``q``) is
    closest to ``target`` (3,), within [lo, hi], with ``rest_weight`` (m^2 per rad^2) towards ``rest``.
    Returns (pose (J,), its tip under the model (3,))."""
    if all(axis is None for axis in axes):  # the field shows no joint moving anything: stay
        return q, tip
    delta = torch.zeros_like(q, requires_grad=True)
    opt = torch.optim.Adam([delta], lr=lr)
    for step in range(steps):
        for group in opt.param_groups:
            group["lr"] = lr * 0.1 ** (step / max(1, steps - 1))
        loss = ((turn_chain(tip, axes, delta) - target) ** 2).sum() + rest_weight * ((q + delta - rest) ** 2).sum()
        opt.zero_grad()
        loss.backward()
        opt.step()
        with torch.no_grad():
            delta.copy_(torch.maximum(torch.minimum(q + delta, hi), lo) - q)
    with torch.no_grad():
        return (q + delta).detach(), turn_chain(tip, axes, delta).detach()


def _reach(ee: ChainEndEffector, q: torch.Tensor, target: torch.Tensor, relinearize: int, tolerance: float,
           lo: torch.Tensor, hi: torch.Tensor, rest: torch.Tensor, rest_weight: float) -> tuple[torch.Tensor,
                                                                                              torch.Tensor]:
    """Move from ``q`` towards ``target`` (see the module docstring); (pose, the self-model's tip there): the
    pose of those visited that the self-model believes closest, so a step the local model gets wrong is undone."""
    tip, axes = ee.locate(q)
    best_q, best_tip, best = q, tip, float((tip - target).norm())
    for _ in range(relinearize):
        if best <= tolerance:
            break
        q, _ = solve_local(tip, axes, q, target, lo, hi, rest, rest_weight)
        tip, axes = ee.locate(q)
        miss = float((tip - target).norm())
        if miss < best:
            best_q, best_tip, best = q, tip, miss
    return best_q, best_tip


def follow_chain(ee: ChainEndEffector, simulator, targets: torch.Tensor, relinearize: int = 4,
                 restarts: int = 4, tolerance: float = 1e-3, rest_weight: float = 1e-5,
                 rest_pose: tuple[float, ...] | None = None, retry_tolerance: float | None = 5e-3,
                 generator: torch.Generator | None = None) -> dict:
    """Follow ``targets`` (T, 3) with the chain ``ee``; the first waypoint from ``restarts`` random poses (the
    one the self-model believes closest is kept), each later one from the previous solution and, where the
    self-model believes that ends farther than ``retry_tolerance`` m from the target (None: never), from
    ``restarts`` random poses as well (a warm start can sit in a fold of the arm's workspace it cannot leave
    locally). Returns :func:`~selfmodel.tasks.trajectory.score_poses`' dict with ``predicted``, the self-model's
    tip at each pose."""
    for name, value, minimum in (("relinearize", relinearize, 1), ("restarts", restarts, 1)):
        if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
            raise ValueError(f"{name} must be an int >= {minimum}, got {value!r}")
    if retry_tolerance is not None and (isinstance(retry_tolerance, bool) or not isinstance(retry_tolerance, (
            int, float)) or not retry_tolerance > 0):
        raise ValueError(f"estimate.retry_tolerance must be a positive distance in metres or null, "
                         f"got {retry_tolerance!r}")
    lo, hi = joint_bounds(simulator)
    targets = check_reachable(targets, straight_reach(simulator))
    rest = torch.zeros(len(lo)) if rest_pose is None else torch.as_tensor(rest_pose, dtype=torch.float32)
    g = generator if generator is not None else torch.Generator().manual_seed(0)

    def believed(qt: tuple[torch.Tensor, torch.Tensor]) -> float:
        return float((qt[1] - target).norm())

    qs, preds = [], []
    for k, target in enumerate(targets):
        tried = [] if k == 0 else [_reach(ee, qs[-1], target, relinearize, tolerance, lo, hi, rest, rest_weight)]
        if k == 0 or (retry_tolerance is not None and believed(tried[0]) > retry_tolerance):
            starts = torch.rand(restarts, len(lo), generator=g) * (hi - lo) + lo
            tried += [_reach(ee, s, target, relinearize, tolerance, lo, hi, rest, rest_weight) for s in starts]
        q, tip = min(tried, key=believed)
        qs.append(q)
        preds.append(tip)
    return score_poses(simulator, torch.stack(qs), targets, predicted=torch.stack(preds))

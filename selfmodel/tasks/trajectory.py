"""Trajectory following through the self-model, as FFKSM does it: gradient descent on the joint angles so that
the self-model's end-effector follows a target path; scored by where the simulated arm's true end-effector goes.

The end-effector the self-model predicts (``soft_end_effector``) is a differentiable version of the
definition in ``selfmodel.ffksm.evaluate``, "the occupied point farthest from the shoulder (the origin)":

    w_i = softmax_i( log sigmoid((alpha_i - tau) / T) + beta * |x_i| ),   ee = sum_i w_i x_i

over a fixed set of query points x_i, with alpha = 1 - exp(-relu(sigma)) the field's occupancy. The sigmoid is a
soft version of the occupancy threshold tau; the softmax on the distance a soft argmax. As T -> 0 and beta -> inf
it is exactly the hard definition; with beta = 200 / m it averages the occupied points within about 5 mm of the
farthest radius, i.e. the tip face rather than one corner of it, which is closer to the tip site the simulator
reports. Gradients reach joints 2 and 3 through alpha (the field's kinematic input); for a field with the
virtual-frame prior the query points are laid out in the frame that joints 0 and 1 carry and rotated with
them, so those two joints get the exact rotation gradient instead of one through the field's spatial detail.
"""

from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

JOINT_LO, JOINT_HI = -math.pi / 2, math.pi / 2  # the project's arm; a simulator's own joint_limits win


def joint_bounds(simulator) -> tuple[torch.Tensor, torch.Tensor]:
    """(N,) lower and upper joint limits of ``simulator`` (float32); the project's arm's when it has none."""
    limits = getattr(simulator, "joint_limits", None)
    if limits is None:
        return torch.full((4,), JOINT_LO), torch.full((4,), JOINT_HI)
    lim = torch.tensor(np.array(limits), dtype=torch.float32)
    return lim[:, 0], lim[:, 1]
AXES = {"x": 0, "y": 1, "z": 2}


def _positive(name: str, value: float) -> float:
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not value > 0:
        raise ValueError(f"{name} must be a positive number, got {value!r}")
    return float(value)


def spiral(
    centre: tuple[float, float, float] = (0.05, 0.0, 0.17),
    radius: float = 0.05,
    pitch: float = 0.03,
    turns: float = 2.0,
    n_waypoints: int = 40,
    axis: str = "x",
) -> torch.Tensor:
    """Waypoints (T, 3), metres, of a helix about ``axis`` through ``centre``.

    The helix makes ``turns`` turns of ``radius`` and advances ``pitch`` per turn along the axis, centred on
    ``centre`` along it. Axis ``x`` (the default) points at the camera: circles in the image plane, depth along
    the helix.
    """
    if axis not in AXES:
        raise ValueError(f"spiral axis must be one of {sorted(AXES)}, got {axis!r}")
    if isinstance(n_waypoints, bool) or not isinstance(n_waypoints, int) or n_waypoints < 2:
        raise ValueError(f"n_waypoints must be an int >= 2, got {n_waypoints!r}")
    _positive("spiral radius", radius)
    _positive("spiral turns", turns)
    if len(centre) != 3:
        raise ValueError(f"spiral centre must be 3 numbers (metres), got {centre!r}")
    theta = torch.linspace(0.0, 2 * math.pi * float(turns), n_waypoints, dtype=torch.float64)
    a = AXES[axis]
    u, v = [k for k in range(3) if k != a]
    pts = torch.zeros(n_waypoints, 3, dtype=torch.float64)
    pts[:, u] = radius * torch.cos(theta)
    pts[:, v] = radius * torch.sin(theta)
    pts[:, a] = float(pitch) * (theta / (2 * math.pi) - float(turns) / 2)
    return (pts + torch.tensor([float(c) for c in centre], dtype=torch.float64)).float()


def check_reachable(targets: torch.Tensor, reach: float) -> torch.Tensor:
    """``targets`` (T, 3) as float32, or ValueError naming the first one beyond ``reach`` metres of the origin."""
    t = torch.as_tensor(targets, dtype=torch.float32)
    if t.ndim != 2 or t.shape[1] != 3 or len(t) == 0:
        raise ValueError(f"targets must have shape (T, 3) with T >= 1, got {tuple(t.shape)}")
    if not torch.isfinite(t).all():
        raise ValueError("targets must be finite")
    dist = t.norm(dim=1)
    far = torch.nonzero(dist > reach).flatten()
    if len(far):
        k = int(far[0])
        raise ValueError(f"target {k} {t[k].tolist()} is {float(dist[k]):.3f} m from the shoulder; "
                         f"the arm reaches at most {reach:.3f} m")
    return t


def ee_query_points(radius: float, spacing: float = 0.01, slab: float | None = 0.025,
                    r_min: float = 0.05) -> torch.Tensor:
    """A fixed query set (N, 3) for ``soft_end_effector``: grid points of ``spacing`` m in the shell
    ``r_min <= |x| <= radius`` and, with ``slab``, only within ``|y| <= slab``.

    With the virtual-frame prior the points live in the frame of joints 0 and 1, where the distal links sweep
    the x-z plane (every later joint pitches about y), so a slab as thick as the links holds them in every pose;
    use ``slab=None`` for a field without the prior (points then stay fixed in the world).
    """
    _positive("query radius", radius)
    _positive("query spacing", spacing)
    n = int(math.floor(radius / spacing))
    c = torch.arange(-n, n + 1, dtype=torch.float32) * spacing
    ys = c if slab is None else c[c.abs() <= slab + 1e-9]
    x, y, z = torch.meshgrid(c, ys, c, indexing="ij")
    pts = torch.stack([x, y, z], -1).reshape(-1, 3)
    r = pts.norm(dim=1)
    return pts[(r <= radius) & (r >= r_min)]


def rotate_out_of_virtual_frame(points: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
    """World points R_z(q0) R_y(q1) p of points (N, 3) given in the frame joints 0 and 1 carry; (P, N, 3)."""
    c0, s0 = torch.cos(q[:, 0])[:, None], torch.sin(q[:, 0])[:, None]
    c1, s1 = torch.cos(q[:, 1])[:, None], torch.sin(q[:, 1])[:, None]
    x, y, z = points[None].unbind(-1)
    xa = c1 * x + s1 * z  # pitch about y
    za = -s1 * x + c1 * z
    return torch.stack([c0 * xa - s0 * y, s0 * xa + c0 * y, za], dim=-1)


def occupancy_gate(alpha: torch.Tensor, threshold: float = 0.5, softness: float = 0.4) -> torch.Tensor:
    """A soft version of ``alpha > threshold``: smoothstep from 0 at ``threshold - softness`` to 1 at
    ``threshold + softness`` (C1, and exactly 0 / 1 outside)."""
    t = ((alpha - (threshold - softness)) / (2 * softness)).clamp(0.0, 1.0)
    return t * t * (3 - 2 * t)


def soft_end_effector(
    field,
    q: torch.Tensor,
    points: torch.Tensor,
    beta: float = 200.0,
    threshold: float = 0.5,
    softness: float = 0.4,
    moving_frame: bool | None = None,
    activation: str = "relu",
) -> torch.Tensor:
    """Differentiable end-effector estimate (P, 3), metres, of poses ``q`` (P, 4) (see the module docstring).

    Args:
        field: callable ``(points (P, N, 3), q (P, 4)) -> (sigma (P, N), vis)``, e.g. ``FFKSMField``.
        points: (N, 3) query set (``ee_query_points``).
        beta: 1/m, sharpness of the soft argmax on distance from the origin.
        threshold, softness: the occupancy threshold on alpha and the half-width of the gate around it.
        moving_frame: the points are in the frame of joints 0 and 1 (default: ``field.virtual_frame_prior``).
        activation: the renderer's density activation, ``relu`` or ``softplus``.
    """
    if activation not in ("relu", "softplus"):
        raise ValueError(f"density activation must be 'relu' or 'softplus', got {activation!r}")
    if moving_frame is None:
        moving_frame = bool(getattr(field, "virtual_frame_prior", False))
    if moving_frame and hasattr(field, "to_world"):  # the field's own virtual frame (any axes and joints)
        world = field.to_world(points, q)
    elif moving_frame:
        world = rotate_out_of_virtual_frame(points, q)
    else:
        world = points[None].expand(len(q), -1, -1)
    sigma, _ = field(world, q)
    alpha = 1.0 - torch.exp(-(F.softplus(sigma) if activation == "softplus" else torch.relu(sigma)))
    gate = occupancy_gate(alpha, threshold, softness)
    # log(gate) -> -inf continuously as the gate closes, so empty space never competes with the body however
    # far out it lies, and nothing is cut off abruptly (which would bias the gradient).
    safe = torch.where(gate > 0, gate, torch.ones_like(gate))
    logits = torch.where(gate > 0, torch.log(safe), torch.full_like(gate, -1e4)) + beta * points.norm(dim=1)[None]
    w = torch.softmax(logits, dim=1)
    return (w[..., None] * world).sum(1)


class SoftEndEffector(nn.Module):
    """The self-model's differentiable end-effector: ``forward(q (P, 4)) -> (P, 3)`` metres.

    Args:
        field: the self-model's field (``FFKSMModule.field``), or any ``(points, q) -> (sigma, vis)``.
        radius: workspace radius (m) the query set covers; see ``ee_query_points`` for ``spacing``, ``slab``,
            ``r_min`` and ``soft_end_effector`` for ``beta``, ``threshold``, ``temperature``.
    """

    def __init__(self, field, radius: float, spacing: float = 0.015, slab: float | None = 0.025,
                 r_min: float = 0.05, beta: float = 200.0, threshold: float = 0.5,
                 softness: float = 0.4, activation: str = "relu") -> None:
        super().__init__()
        self.field = field
        self.moving_frame = bool(getattr(field, "virtual_frame_prior", False))
        axes = getattr(field, "vf_axes", None)
        planar = axes is None or abs(abs(float(axes[1, 1])) - 1.0) < 1e-6  # the slab lies across a y pitch axis
        pts = ee_query_points(radius, spacing, slab if self.moving_frame and planar else None, r_min)
        self.register_buffer("points", pts, persistent=False)
        self.beta, self.threshold, self.softness = beta, threshold, softness
        self.activation = activation

    def forward(self, q: torch.Tensor) -> torch.Tensor:
        return soft_end_effector(self.field, q, self.points, self.beta, self.threshold, self.softness,
                                 self.moving_frame, activation=self.activation)


def _descend(end_effector, q0: torch.Tensor, target: torch.Tensor, steps: int, lr: float,
             rest: torch.Tensor, rest_weight: float, lo: torch.Tensor | float = JOINT_LO,
             hi: torch.Tensor | float = JOINT_HI) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Adam on q (P, 4) towards ``target`` (3,), projected onto the joint limits after every step, the learning
    rate decaying tenfold over ``steps``. Returns the best q seen per start, its estimate and squared error."""
    q = q0.clone().requires_grad_(True)
    opt = torch.optim.Adam([q], lr=lr)
    best_q, best_ee = q0.clone(), torch.zeros(len(q0), 3)
    best_loss = torch.full((len(q0),), float("inf"))
    for step in range(steps + 1):
        ee = end_effector(q)
        loss = ((ee - target) ** 2).sum(-1) + rest_weight * ((q - rest) ** 2).sum(-1)
        with torch.no_grad():
            better = loss < best_loss
            best_loss = torch.where(better, loss, best_loss)
            best_q[better], best_ee[better] = q[better], ee[better]
        if step == steps:
            break
        for group in opt.param_groups:
            group["lr"] = lr * 0.1 ** (step / max(1, steps - 1))
        opt.zero_grad()
        loss.sum().backward()
        opt.step()
        with torch.no_grad():
            q.copy_(torch.maximum(torch.minimum(q, torch.as_tensor(hi)), torch.as_tensor(lo)))
    return best_q.detach(), best_ee.detach(), best_loss.detach()


def _check_int(name: str, value: object, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError(f"{name} must be an int >= {minimum}, got {value!r}")
    return value


def follow_trajectory(
    end_effector,
    simulator,
    targets: torch.Tensor,
    steps: int = 40,
    first_steps: int = 100,
    lr: float = 0.1,
    restarts: int = 4,
    rest_weight: float = 1e-5,
    rest_pose: tuple[float, ...] | None = None,
    generator: torch.Generator | None = None,
) -> dict:
    """Follow ``targets`` (T, 3) by gradient descent through ``end_effector``; score with the true arm.

    The first waypoint is solved from ``restarts`` random poses (uniform in the joint limits, from
    ``generator``) for ``first_steps`` steps and the one the model thinks is closest is kept; every later
    waypoint starts from the previous solution (warm start) for ``steps`` steps.

    Args:
        end_effector: differentiable ``q (P, 4) -> (P, 3)``, e.g. ``SoftEndEffector(module.field, radius)``;
            its parameters are frozen while this runs.
        simulator: ``sim.arm.ArmSimulator`` of the arm (for the true end-effector and validity only; never
            inside the optimisation).
    Returns:
        dict with ``q`` (T, 4), ``predicted`` (T, 3) the model's estimate, ``achieved`` (T, 3) the true
        end-effector, ``error`` (T,) metres between achieved and target, ``model_error`` (T,) metres between
        predicted and target, ``valid`` (T,) bool (no self-collision), and floats ``error_mean``, ``error_max``.
    """
    _check_int("steps", steps, 1)
    _check_int("first_steps", first_steps, 1)
    _check_int("restarts", restarts, 1)
    _positive("lr", lr)
    lo, hi = joint_bounds(simulator)
    n = len(lo)
    reach = float(np.linalg.norm(simulator.end_effector(np.clip(np.zeros(n), lo.numpy(), hi.numpy()))))
    targets = check_reachable(targets, reach)
    if not rest_weight >= 0:
        raise ValueError(f"rest_weight must be >= 0 (m^2 per rad^2), got {rest_weight!r}")
    rest = torch.zeros(n) if rest_pose is None else torch.as_tensor(rest_pose, dtype=torch.float32)
    if rest.shape != (n,):
        raise ValueError(f"rest_pose must be {n} joint angles (radians), got {rest_pose!r}")
    g = generator if generator is not None else torch.Generator().manual_seed(0)
    params = list(end_effector.parameters()) if isinstance(end_effector, nn.Module) else []
    requires = [p.requires_grad for p in params]
    for p in params:
        p.requires_grad_(False)
    try:
        qs, preds = [], []
        starts = torch.rand(restarts, n, generator=g) * (hi - lo) + lo
        for k, target in enumerate(targets):
            if k == 0:
                q, ee, loss = _descend(end_effector, starts, target, first_steps, lr, rest, rest_weight, lo, hi)
                best = int(loss.argmin())
                q, ee = q[best : best + 1], ee[best : best + 1]
            else:
                q, ee, _ = _descend(end_effector, qs[-1], target, steps, lr, rest, rest_weight, lo, hi)
            qs.append(q)
            preds.append(ee)
    finally:
        for p, r in zip(params, requires, strict=True):
            p.requires_grad_(r)
    return score_poses(simulator, torch.cat(qs), targets, predicted=torch.cat(preds))


def score_poses(simulator, q: torch.Tensor, targets: torch.Tensor, predicted: torch.Tensor | None = None) -> dict:
    """Where the simulated arm's end-effector goes at poses q (T, 4) against ``targets`` (T, 3)."""
    qn = q.detach().double().numpy()
    achieved = torch.from_numpy(np.stack([simulator.end_effector(qk) for qk in qn])).float()
    error = (achieved - targets).norm(dim=1)
    out = {
        "q": q.detach().float(),
        "achieved": achieved,
        "error": error,
        "valid": torch.tensor([bool(simulator.is_valid(qk)) for qk in qn]),
        "error_mean": float(error.mean()),
        "error_max": float(error.max()),
    }
    if predicted is not None:
        out["predicted"] = predicted.detach().float()
        out["model_error"] = (out["predicted"] - targets).norm(dim=1)
    return out


def ik_floor(simulator, targets: torch.Tensor, restarts: int = 8, tol: float = 1e-4,
             generator: torch.Generator | None = None) -> dict:
    """The simulator's own inverse kinematics on ``targets``: the best a perfect self-model could do.

    L-BFGS-B within the joint limits on the squared distance of ``simulator.end_effector`` to each target,
    warm-started from the previous waypoint; where that ends farther than ``tol`` m, ``restarts`` random starts
    are tried as well. Same outputs as ``score_poses``.
    """
    from scipy.optimize import minimize

    g = generator if generator is not None else torch.Generator().manual_seed(0)
    targets = torch.as_tensor(targets, dtype=torch.float32)
    lo_t, hi_t = joint_bounds(simulator)
    lo, hi = lo_t.double().numpy(), hi_t.double().numpy()
    bounds = list(zip(lo, hi, strict=True))

    def solve(x0: np.ndarray, t: np.ndarray):
        f = lambda x: float(np.sum((simulator.end_effector(np.clip(x, lo, hi)) - t) ** 2))  # noqa: E731
        res = minimize(f, x0, method="L-BFGS-B", bounds=bounds, options={"eps": 1e-5, "maxiter": 200})
        return np.clip(res.x, lo, hi), math.sqrt(max(res.fun, 0.0))

    qs: list[np.ndarray] = []
    for k, target in enumerate(targets.double().numpy()):
        tries = [qs[-1]] if k else []
        best_q, best_err = None, float("inf")
        for attempt in range(len(tries) + restarts):
            if attempt >= len(tries) and best_err <= tol:
                break
            x0 = tries[attempt] if attempt < len(tries) else (
                torch.rand(len(lo), generator=g, dtype=torch.float64).numpy() * (hi - lo) + lo)
            qk, err = solve(x0, target)
            if err < best_err:
                best_q, best_err = qk, err
        qs.append(best_q)
    return score_poses(simulator, torch.from_numpy(np.stack(qs)).float(), targets)

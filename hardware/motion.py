"""Goals on the wire: straight joint-space paths under a velocity and acceleration limit, collision-checked.

A move from ``q0`` to ``q1`` follows the straight line between them with one scalar trapezoidal profile for
all joints, scaled so that no joint ``j`` moves faster than its ``max_velocity[j]`` (rad/s) or accelerates
harder than its ``max_acceleration[j]`` (rad/s²; one value for every joint, or one per joint); the joint
closest to its limit sets the pace and the others move proportionally slower, so every joint starts and stops
together. :func:`interpolate` samples that profile every ``period`` seconds: consecutive goals of joint ``j``
then differ by at most ``max_velocity[j] * period`` and their second differences by at most
``max_acceleration[j] * period²``, which is what the tests check on the wire. :func:`path_is_valid` checks
the simulator's self-collision test along a path (every ``step`` radians), and :func:`plan` routes a move
through a via pose (the rest pose) when the straight line is not free.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

Validity = Callable[[np.ndarray], bool]


def profile_duration(distance: float, max_velocity: float, max_acceleration: float) -> float:
    """Seconds a trapezoidal (or triangular, for short moves) profile needs to travel ``distance`` rad."""
    if distance <= 0:
        return 0.0
    if distance >= max_velocity**2 / max_acceleration:  # reaches full speed
        return distance / max_velocity + max_velocity / max_acceleration
    return 2.0 * math.sqrt(distance / max_acceleration)


def profile_position(t: np.ndarray, distance: float, max_velocity: float, max_acceleration: float) -> np.ndarray:
    """Travelled distance (rad) at times ``t`` (s) of the profile of :func:`profile_duration`."""
    t = np.asarray(t, dtype=np.float64)
    total = profile_duration(distance, max_velocity, max_acceleration)
    if total == 0.0:
        return np.zeros_like(t)
    peak = min(max_velocity, math.sqrt(distance * max_acceleration))
    t_acc = peak / max_acceleration
    t = np.clip(t, 0.0, total)
    rising = 0.5 * max_acceleration * t**2
    cruise = 0.5 * max_acceleration * t_acc**2 + peak * (t - t_acc)
    falling = distance - 0.5 * max_acceleration * (total - t) ** 2
    s = np.where(t < t_acc, rising, np.where(t <= total - t_acc, cruise, falling))
    return np.clip(s, 0.0, distance)


Limits = float | Sequence[float] | np.ndarray


def _pace(delta: np.ndarray, max_velocity: Limits, max_acceleration: Limits) -> tuple[float, float]:
    """(velocity, acceleration) of the normalised progress s in [0, 1] of the move ``delta`` (n,): joint j
    travels ``delta[j] * s``, so its speed is ``|delta[j]| ds/dt``; the tightest joint bounds ds/dt."""
    v = np.broadcast_to(np.asarray(max_velocity, dtype=np.float64), delta.shape)
    a = np.broadcast_to(np.asarray(max_acceleration, dtype=np.float64), delta.shape)
    moving = np.abs(delta) > 0
    d = np.abs(delta[moving])
    return float(np.min(v[moving] / d)), float(np.min(a[moving] / d))


def move_duration(delta: np.ndarray, max_velocity: Limits, max_acceleration: Limits) -> float:
    """Seconds the straight move ``delta`` (n,) rad takes under per-joint (or common) limits (rad/s, rad/s²)."""
    delta = np.asarray(delta, dtype=np.float64)
    if not np.any(delta):
        return 0.0
    v, a = _pace(delta, max_velocity, max_acceleration)
    return profile_duration(1.0, v, a)


def interpolate(
    q0: np.ndarray, q1: np.ndarray, max_velocity: Limits, max_acceleration: Limits, period: float
) -> np.ndarray:
    """Goals (K, n) every ``period`` s from ``q0`` (excluded) to ``q1`` (the last row, exactly); K >= 1.

    Args:
        q0, q1: (n,) radians.
        max_velocity: rad/s, max_acceleration: rad/s²: one bound for every joint, or (n,) one per joint.
        period: seconds between goals.

    Example:
        >>> interpolate(np.zeros(2), np.array([1.0, -0.5]), 1.0, 4.0, 0.1)[-1]
        array([ 1. , -0.5])
    """
    q0, q1 = np.asarray(q0, dtype=np.float64), np.asarray(q1, dtype=np.float64)
    delta = q1 - q0
    if not np.any(delta):
        return q1[None].copy()
    v, a = _pace(delta, max_velocity, max_acceleration)
    total = profile_duration(1.0, v, a)
    k = max(1, math.ceil(total / period - 1e-9))
    s = profile_position(np.arange(1, k + 1) * period, 1.0, v, a)
    out = q0 + s[:, None] * delta
    out[-1] = q1
    return out


def path_is_valid(q0: np.ndarray, q1: np.ndarray, is_valid: Validity, step: float = 0.05) -> bool:
    """True when every pose on the straight line q0 -> q1, sampled every ``step`` rad (max-norm), is valid."""
    q0, q1 = np.asarray(q0, dtype=np.float64), np.asarray(q1, dtype=np.float64)
    n = max(1, math.ceil(float(np.abs(q1 - q0).max(initial=0.0)) / step))
    return all(is_valid(q0 + (q1 - q0) * (i / n)) for i in range(n + 1))


def plan(
    q0: np.ndarray, q1: np.ndarray, is_valid: Validity | None, via: np.ndarray | None = None, step: float = 0.05
) -> list[np.ndarray]:
    """Waypoints (each (n,) rad) of a collision-free path from q0 to q1: ``[q1]`` or ``[via, q1]``.

    Raises ValueError when neither the straight line nor the route through ``via`` is free.
    """
    q1 = np.asarray(q1, dtype=np.float64)
    if is_valid is None or path_is_valid(q0, q1, is_valid, step):
        return [q1]
    if via is not None and path_is_valid(q0, via, is_valid, step) and path_is_valid(via, q1, is_valid, step):
        return [np.asarray(via, dtype=np.float64), q1]
    raise ValueError(
        f"no collision-free path from {np.round(q0, 3).tolist()} to {np.round(q1, 3).tolist()} rad "
        "(straight or through arm.rest); check arm.limits and arm.rest"
    )

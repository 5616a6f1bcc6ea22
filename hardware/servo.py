"""The servo-bus interface the recorder and the preview use, and limited, fault-checked motion.

Safety rules every implementation follows:

- every goal on the wire lies on a checked path: torque goes on holding the joints where two agreeing reads
  put them (:meth:`ServoBus.enable_torque`, refused with torque off when a joint is outside ``arm.limits``),
  and every later goal is inside the limits and at most one speed-limited step from the goal before it
  (:meth:`ServoBus.write_goals`); moves go through :meth:`ServoBus.move_to`, which interpolates them within
  ``arm.max_velocity`` and ``arm.max_acceleration`` along a collision-free path;
- a position read is used only once plausible (:meth:`ServoBus.measure`, the rules of
  :mod:`hardware.readings`): a glitch is read again, one that persists is a named fault;
- no goal is sent farther than ``arm.following_error`` from where the joint was last measured: a joint that
  falls that far behind is waited for, sending nothing, and stops the move (:class:`FollowingError`) once it no
  longer moves towards its goal (a silent stall);
- a servo that shut itself down raises :class:`ServoFaultError`, a joint that does not reach its goal raises
  :class:`SettleTimeoutError`, both after the hardware errors were read.

The errors themselves (which servo, which joint, what to do) are :mod:`hardware.faults`'. Implementations:
:class:`hardware.bus.DynamixelBus` (the real XL330 arm) and :class:`hardware.sim_arm.SimArmBus` (MuJoCo).
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from collections.abc import Callable

import numpy as np

from hardware.config import RAD_PER_TICK, ArmConfig, check_within_limits
from hardware.faults import (
    BusError,
    BusTimeoutError,
    FollowingError,
    ImplausibleReadError,
    OutOfLimitsError,
    ServoError,
    ServoFaultError,
    one_or_all,
)
from hardware.motion import interpolate, plan
from hardware.readings import PositionReads

__all__ = ["BusError", "BusTimeoutError", "ServoBus", "ServoFaultError", "SettleTimeoutError"]
FAULT_POLL_S = 0.25  # a moving arm's positions (and so its faults) are read at least this often
MIN_PROGRESS_TICKS = 2  # a lagging joint that moves less than this towards its goal between two reads stalled


class SettleTimeoutError(TimeoutError):
    """The joints did not reach their goal within ``settle_timeout`` and no servo reports a fault."""


class ServoBus(ABC):
    """All joints of one arm. Angles are radians, shape (n_joints,), in the calibrated joint frame."""

    def __init__(self, config: ArmConfig) -> None:
        self.config = config
        self.limits = config.limits_array
        self._goal: np.ndarray | None = None

    @property
    def n_joints(self) -> int:
        return self.config.n_joints

    @property
    def goal(self) -> np.ndarray | None:
        """The goal held: the last one sent while torque is on, (n,) radians, or None (torque off)."""
        return None if self._goal is None else self._goal.copy()

    @abstractmethod
    def _torque_on(self) -> None:
        """Torque on, every servo (its goal is already the hold pose)."""

    @abstractmethod
    def _torque_off(self) -> None:
        """Torque off, every servo."""

    @abstractmethod
    def read_positions(self) -> np.ndarray:
        """One raw read of the joint angles, (n,) float64 radians: use :meth:`measure` for a checked one."""

    @abstractmethod
    def _send_goals(self, q: np.ndarray) -> None:
        """Send already-checked goals (n,) radians to all joints at once."""

    def check_faults(self) -> None:  # noqa: B027 - a bus without fault reporting has nothing to check
        """Raise :class:`ServoFaultError` (:class:`~hardware.faults.MultiServoError` for several) if a servo
        reports a hardware error (nothing to check here)."""

    def enable_torque(self) -> None:
        """Torque on, holding where the joints are: Goal Position is first set to the measured pose (two
        agreeing reads), so neither an old goal left in the register nor a glitched read can make the arm jump.

        Raises :class:`~hardware.faults.OutOfLimitsError` (torque stays off, nothing sent) when a joint is
        outside ``arm.limits``.
        """
        self._goal = None  # torque is off: an old goal says nothing about where the joints are now
        hold = self.hold_pose()
        self._send_goals(hold)
        self._goal = hold
        self._torque_on()

    def disable_torque(self) -> None:
        """Torque off on every servo; afterwards no goal is held."""
        try:
            self._torque_off()
        finally:
            self._goal = None

    def hold_pose(self) -> np.ndarray:
        """Where the joints are, (n,) rad, as a goal: two agreeing reads, inside ``arm.limits`` (half a tick of
        quantisation allowed, and clipped away), else :class:`~hardware.faults.OutOfLimitsError` for each joint
        outside."""
        cfg = self.config
        q = self.measure(None)
        slack = RAD_PER_TICK / 2
        outside = np.flatnonzero((q < self.limits[:, 0] - slack) | (q > self.limits[:, 1] + slack))
        if len(outside):
            raise one_or_all([OutOfLimitsError(cfg.ids[j], cfg.joint_names[j], int(j), float(q[j]),
                                               tuple(self.limits[j])) for j in outside])
        return np.clip(q, self.limits[:, 0], self.limits[:, 1])

    def measure(
        self, reference: np.ndarray | None = None, tolerance: float | None = None, confirm: bool = False,
    ) -> np.ndarray:
        """Joint angles (n,) rad from reads that are plausible (:mod:`hardware.readings`).

        ``reference``: the goal the joints hold (None: torque off, then every value needs two agreeing reads, as
        with ``confirm``); ``tolerance``: how far from it a read may be (default ``arm.following_error +
        arm.read_tolerance``). A joint without a usable value is read again, at most ``arm.retries + 2`` reads in
        all; then the hardware errors are read (a fault comes first) and each such joint is named: one whose reads
        agree but lie too far from its goal as :class:`~hardware.faults.FollowingError`, one whose reads do not
        agree as :class:`~hardware.faults.ImplausibleReadError` (:class:`~hardware.faults.MultiServoError` for several).
        """
        cfg = self.config
        limit = cfg.following_error + cfg.read_tolerance if tolerance is None else tolerance
        reads = PositionReads(reference, limit, cfg.read_tolerance, cfg.velocity_limits, confirm)
        for _ in range(cfg.retries + 2):
            reads.add(self.read_positions(), self._now())
            if reads.done:
                return reads.value
        self.check_faults()
        verdict = reads.verdict()
        errors: list[ServoError] = []
        for j in range(self.n_joints):
            dxl_id, joint = cfg.ids[j], cfg.joint_names[j]
            if j in verdict.elsewhere and reference is not None:
                errors.append(FollowingError(dxl_id, joint, float(verdict.position[j]), float(reference[j]),
                                             cfg.following_error))
            elif j in verdict.implausible:
                goal = None if reference is None else float(reference[j])
                errors.append(ImplausibleReadError(dxl_id, joint, reads.history(j), goal, cfg.read_tolerance))
        raise one_or_all(errors)

    def write_goals(self, q: np.ndarray) -> None:
        """Command all joints at once: one step of a checked path.

        ValueError, and nothing sent, if a goal is outside the limits, if torque is off (no goal held: there is
        no path to step along; :meth:`enable_torque` starts one) or if a joint's goal is more than its
        ``arm.max_velocity × arm.command_period`` from the goal before. :meth:`move_to` is the way to go
        somewhere.
        """
        cfg = self.config
        q = check_within_limits(q, self.limits, cfg.joint_names)
        if self._goal is None:
            raise ValueError("no goal is held (torque is off): enable_torque() first, then move_to()")
        step = cfg.velocity_limits * cfg.command_period
        jump = np.flatnonzero(np.abs(q - self._goal) > step * (1 + 1e-9) + 1e-12)
        if len(jump):
            j = int(jump[0])
            raise ValueError(
                f"goal for joint {j} ({cfg.joint_names[j]}) = {q[j]:.4f} rad is {abs(q[j] - self._goal[j]):.4f} rad "
                f"from the goal before ({self._goal[j]:.4f}), more than one step of {step[j]:.4f} rad "
                "(arm.max_velocity × arm.command_period); use move_to()"
            )
        self._send_goals(q)
        self._goal = q.copy()

    def move_to(
        self,
        q: np.ndarray,
        is_valid: Callable[[np.ndarray], bool] | None = None,
        via: np.ndarray | None = None,
        max_velocity: float | None = None,
    ) -> int:
        """Go to ``q`` (n,) rad along a collision-free path (:func:`hardware.motion.plan`) from the goal held, one
        interpolated goal every ``config.command_period`` s (never sooner) within every joint's
        ``arm.max_velocity`` / ``arm.max_acceleration`` (``max_velocity``, one value for all joints, may only
        lower the speed). Every waypoint is checked against the limits before the first one is sent.

        The joints are measured before the first goal, at least every 0.25 s, and whenever the next goal would
        be more than ``arm.following_error`` from the last measurement; then the move waits, sending nothing,
        until every joint is within that distance of it, and stops with :class:`~hardware.faults.FollowingError`
        (after reading the hardware errors) for a joint that no longer moves towards it. Returns the number of
        goals sent.
        """
        cfg = self.config
        q = check_within_limits(q, self.limits, cfg.joint_names)
        if self._goal is None:
            raise ValueError("move_to() with torque off: enable_torque() first (it holds the joints where they are)")
        v = cfg.velocity_limits
        if max_velocity is not None:
            v = np.minimum(float(max_velocity), v)
        start = self._goal.copy()
        waypoints = plan(start, q, is_valid, via)
        goals, prev = [], start
        for w in waypoints:
            goals.append(interpolate(prev, w, v, cfg.acceleration_limits, cfg.command_period))
            prev = w
        steps = np.concatenate(goals)
        for row in steps:
            check_within_limits(row, self.limits, cfg.joint_names)
        poll_every = max(1, round(FAULT_POLL_S / cfg.command_period))
        measured, since = self._catch_up(steps[0]), 0
        next_time = self._now()
        for row in steps:
            if since >= poll_every or np.any(np.abs(row - measured) > cfg.following_error):
                measured, since = self._catch_up(row), 0
            wait = next_time - self._now()
            if wait > 0:
                self._sleep(wait)
            self.write_goals(row)
            next_time = self._now() + cfg.command_period
            since += 1
        return len(steps)

    def _catch_up(self, row: np.ndarray) -> np.ndarray:
        """The measured angles once every joint is within ``arm.following_error`` of ``row``, the next goal:
        while one is farther, measure again every ``poll_interval`` (nothing sent; two agreeing reads each, so a
        glitch cannot fake a stall) as long as it moves towards ``row``; :class:`~hardware.faults.FollowingError`
        for joints that stopped, or that are still that far after ``settle_timeout``."""
        cfg = self.config
        limit = cfg.following_error
        q = self.measure(self._goal)
        if not np.any(np.abs(row - q) > limit):
            return q
        q, t = self.measure(self._goal, confirm=True), self._now()
        t0 = t
        while True:
            still = np.abs(row - q) > limit
            if not still.any():
                return q
            self._sleep(cfg.poll_interval)
            prev, t_prev = q, t
            q, t = self.measure(self._goal, confirm=True), self._now()
            progress = (q - prev) * np.sign(row - prev)
            need = np.maximum(MIN_PROGRESS_TICKS * RAD_PER_TICK, 0.1 * cfg.velocity_limits * (t - t_prev))
            still = np.abs(row - q) > limit
            stuck = still & (progress < need)
            if not stuck.any() and t - t0 > cfg.settle_timeout:
                stuck = still
            if stuck.any():
                self.check_faults()
                raise one_or_all([FollowingError(cfg.ids[j], cfg.joint_names[j], float(q[j]), float(row[j]), limit)
                                  for j in np.flatnonzero(stuck)])

    def _now(self) -> float:
        return time.monotonic()

    def _sleep(self, seconds: float) -> None:
        time.sleep(seconds)

    def wait_until_settled(self, tol: float | None = None, timeout: float | None = None) -> np.ndarray:
        """Poll until every joint is within ``tol`` rad of its goal in two reads in a row; return the second
        (n,) rad.

        After ``timeout`` seconds (defaults from the config) the servos' hardware errors are read: a fault
        raises :class:`ServoFaultError`, otherwise :class:`SettleTimeoutError` names the joints still off.
        """
        if self._goal is None:
            raise ValueError("wait_until_settled called with no goal held (torque off)")
        tol = self.config.settle_tol if tol is None else tol
        timeout = self.config.settle_timeout if timeout is None else timeout
        deadline = self._now() + timeout
        settled_before = False
        while True:
            q = self.measure(self._goal)
            err = np.abs(q - self._goal)
            settled = bool(np.all(err <= tol))
            if settled and settled_before:
                return q
            settled_before = settled
            if settled:
                continue  # confirm with the next read at once
            if self._now() >= deadline:
                self.check_faults()
                off = ", ".join(
                    f"joint {j} ({self.config.joint_names[j]}) off by {err[j]:.4f} rad"
                    for j in np.flatnonzero(err > tol)
                )
                raise SettleTimeoutError(f"arm did not settle within {timeout} s (tol {tol} rad): {off}")
            self._sleep(self.config.poll_interval)

    def close(self) -> None:
        """Turn torque off and release the bus."""
        self.disable_torque()

    def __enter__(self) -> ServoBus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

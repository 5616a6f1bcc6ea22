"""The servo-bus interface the recorder and the preview use, its errors, and limited, fault-checked motion.

Safety rules every implementation follows: a goal outside the configured limits is refused before anything
is sent; moves go through :meth:`ServoBus.move_to`, which interpolates them within ``arm.max_velocity`` and
``arm.max_acceleration`` along a collision-free path and polls for faults; a servo that shut itself down
raises :class:`ServoFaultError` (which servo, which fault, what to do); a joint that does not reach its goal
raises :class:`SettleTimeoutError` after the hardware errors were read. Implementations:
:class:`hardware.bus.DynamixelBus` (the real XL330 arm) and :class:`hardware.sim_arm.SimArmBus` (MuJoCo).
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from collections.abc import Callable

import numpy as np

from hardware import protocol as p
from hardware.config import ArmConfig, check_within_limits
from hardware.motion import interpolate, plan

FOLLOWING_ERROR = 0.3  # rad behind the goal sent 0.25 s earlier: reason to read the hardware error status
FAULT_ADVICE = {
    p.HW_OVERLOAD: "free the joint (a jam, a cable, a collision) and lower arm.max_acceleration or the load",
    p.HW_OVERHEATING: "let the servo cool down and pace the recording (record.min_frame_interval)",
    p.HW_INPUT_VOLTAGE: "check the 5 V supply and its cable (3.7-6 V at the servo)",
    p.HW_ELECTRICAL_SHOCK: "check the wiring and the supply for a short",
    p.HW_ENCODER: "check the servo (an encoder error that returns after a reboot means a broken servo)",
}



class BusError(RuntimeError):
    """The bus answered, but wrongly (corrupt packets after every retry, or a servo reported an error)."""


class BusTimeoutError(BusError, TimeoutError):
    """No answer: the servo is unpowered, unplugged, or has another ID or baud rate."""


class ServoFaultError(BusError):
    """A servo shut itself down (Hardware Error Status != 0): which one, why, and what to do."""

    def __init__(self, dxl_id: int, joint: str, status: int) -> None:
        self.dxl_id, self.joint, self.status = dxl_id, joint, status
        advice = "; ".join(text for bit, text in FAULT_ADVICE.items() if status & bit) or "check the servo"
        super().__init__(
            f"servo ID {dxl_id} ({joint}) shut down: {p.describe_hardware_error(status)} (Hardware Error Status "
            f"0x{status:02x}, address 70); its torque is off. What to do: {advice}; then power-cycle the arm or "
            f"reboot the servo (python -m hardware.reboot ids=[{dxl_id}]) and run the same command again "
            "(a recording resumes where it stopped)"
        )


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
        """The last goal sent, (n,) radians, or None."""
        return None if self._goal is None else self._goal.copy()

    @abstractmethod
    def enable_torque(self) -> None: ...

    @abstractmethod
    def disable_torque(self) -> None: ...

    @abstractmethod
    def read_positions(self) -> np.ndarray:
        """Measured joint angles, (n,) float64 radians."""

    @abstractmethod
    def _send_goals(self, q: np.ndarray) -> None:
        """Send already-checked goals (n,) radians to all joints at once."""

    def check_faults(self) -> None:  # noqa: B027 - a bus without fault reporting has nothing to check
        """Raise :class:`ServoFaultError` if a servo reports a hardware error (nothing to check here)."""

    def write_goals(self, q: np.ndarray) -> None:
        """Command all joints at once; ValueError (and nothing sent) if any goal is outside the limits.

        This is one step: :meth:`move_to` is the way to go somewhere within the speed limits.
        """
        q = check_within_limits(q, self.limits, self.config.joint_names)
        self._send_goals(q)
        self._goal = q.copy()

    def move_to(
        self,
        q: np.ndarray,
        is_valid: Callable[[np.ndarray], bool] | None = None,
        via: np.ndarray | None = None,
        max_velocity: float | None = None,
    ) -> int:
        """Go to ``q`` (n,) rad along a collision-free path (:func:`hardware.motion.plan`), one interpolated
        goal every ``config.command_period`` s within every joint's ``arm.max_velocity`` /
        ``arm.max_acceleration`` (``max_velocity``, one value for all joints, may only lower the speed).
        Every waypoint is checked against the limits before the first one is sent; faults are polled about
        every 0.25 s. Returns the number of goals sent.
        """
        cfg = self.config
        q = check_within_limits(q, self.limits, cfg.joint_names)
        v = cfg.velocity_limits
        if max_velocity is not None:
            v = np.minimum(float(max_velocity), v)
        start = self._goal if self._goal is not None else self.read_positions()
        waypoints = plan(start, q, is_valid, via)
        goals, prev = [], start
        for w in waypoints:
            goals.append(interpolate(prev, w, v, cfg.acceleration_limits, cfg.command_period))
            prev = w
        steps = np.concatenate(goals)
        for row in steps:
            check_within_limits(row, self.limits, cfg.joint_names)
        poll_every = max(1, round(0.25 / cfg.command_period))
        deadline = self._now()
        for k, row in enumerate(steps):
            self.write_goals(row)
            deadline += cfg.command_period
            if (k + 1) % poll_every == 0:
                # a shut-down servo reports itself here (alert bit: ServoFaultError); one that lags far
                # behind its goals is asked for its hardware error, in case the bus does not set the bit
                lag = np.abs(self.read_positions() - steps[max(0, k - poll_every)])
                if lag.max() > FOLLOWING_ERROR:
                    self.check_faults()
            wait = deadline - self._now()
            if wait > 0:
                self._sleep(wait)
        return len(steps)

    def _now(self) -> float:
        return time.monotonic()

    def _sleep(self, seconds: float) -> None:
        time.sleep(seconds)

    def wait_until_settled(self, tol: float | None = None, timeout: float | None = None) -> np.ndarray:
        """Poll until every joint is within ``tol`` rad of its goal; return the measured angles (n,).

        After ``timeout`` seconds (defaults from the config) the servos' hardware errors are read: a fault
        raises :class:`ServoFaultError`, otherwise :class:`SettleTimeoutError` names the joints still off.
        """
        if self._goal is None:
            raise ValueError("wait_until_settled called before any write_goals")
        tol = self.config.settle_tol if tol is None else tol
        timeout = self.config.settle_timeout if timeout is None else timeout
        deadline = self._now() + timeout
        while True:
            q = self.read_positions()
            err = np.abs(q - self._goal)
            if np.all(err <= tol):
                return q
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

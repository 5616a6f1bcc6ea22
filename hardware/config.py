"""Arm configuration: serial port, servo IDs, calibration and joint limits, checked once.

Calibration maps a servo's raw position (ticks, 4096 per revolution, 2048 at the horn's centre) to the joint
angle the self-model uses::

    q = direction * (ticks - 2048 - offset) * 2π / 4096

``offset`` (ticks) is what the servo reads at the arm's zero pose minus 2048; ``direction`` (+1 or -1) flips a
servo mounted the other way round. See docs/real_arm.md for how to measure both.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

TICKS_PER_REV = 4096
CENTER_TICK = 2048
MAX_TICK = 4095
BAUDRATES = (9600, 57600, 115200, 1_000_000, 2_000_000, 3_000_000, 4_000_000)
DEFAULT_LIMITS = ((-math.pi / 2, math.pi / 2),) * 4
MAX_VELOCITY = 10.0  # rad/s: XL330-M288 no-load speed at 5 V (103 rev/min) is 10.8 rad/s
MAX_ACCELERATION = 200.0  # rad/s^2


@dataclass(frozen=True)
class ArmConfig:
    """Everything the bus needs to talk to the arm. Angles in radians, offsets in ticks."""

    port: str = "/dev/ttyUSB0"
    baudrate: int = 57600
    ids: tuple[int, ...] = (1, 2, 3, 4)
    joint_names: tuple[str, ...] = ("base_yaw", "shoulder", "elbow", "wrist")
    offsets: tuple[int, ...] = (0, 0, 0, 0)
    directions: tuple[int, ...] = (1, 1, 1, 1)
    limits: tuple[tuple[float, float], ...] = DEFAULT_LIMITS
    rest: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
    model_number: int | None = 1200  # XL330-M288-T; None skips the check
    retries: int = 3
    settle_tol: float = 0.02
    settle_timeout: float = 3.0
    poll_interval: float = 0.01
    max_velocity: float = 1.5  # rad/s per joint: about 86 deg/s, gentle on a printed arm
    max_acceleration: float = 6.0  # rad/s^2
    command_period: float = 0.02  # s between interpolated goals on the wire

    def __post_init__(self) -> None:
        n = len(self.ids)
        if n == 0:
            raise ValueError("arm.ids is empty; give one Dynamixel ID per joint, e.g. [1, 2, 3, 4]")
        if len(set(self.ids)) != n or not all(0 <= i <= 252 for i in self.ids):
            raise ValueError(f"arm.ids = {list(self.ids)}; need {n} distinct IDs in 0..252")
        for name in ("joint_names", "offsets", "directions", "limits", "rest"):
            if len(getattr(self, name)) != n:
                raise ValueError(f"arm.{name} has {len(getattr(self, name))} entries; arm.ids has {n}")
        if self.baudrate not in BAUDRATES:
            raise ValueError(f"arm.baudrate = {self.baudrate}; allowed: {list(BAUDRATES)}")
        if any(d not in (1, -1) for d in self.directions):
            raise ValueError(f"arm.directions = {list(self.directions)}; each must be 1 or -1")
        if self.retries < 0:
            raise ValueError(f"arm.retries = {self.retries}; must be >= 0")
        if self.settle_tol <= 0 or self.settle_timeout <= 0 or self.poll_interval <= 0:
            raise ValueError(
                f"arm.settle_tol/settle_timeout/poll_interval = {self.settle_tol}/{self.settle_timeout}/"
                f"{self.poll_interval}; all must be > 0"
            )
        if not 0 < self.max_velocity <= MAX_VELOCITY:
            raise ValueError(
                f"arm.max_velocity = {self.max_velocity} rad/s; allowed: (0, {MAX_VELOCITY}] "
                "(the XL330-M288's no-load speed)"
            )
        if not 0 < self.max_acceleration <= MAX_ACCELERATION:
            raise ValueError(
                f"arm.max_acceleration = {self.max_acceleration} rad/s^2; allowed: (0, {MAX_ACCELERATION}]"
            )
        if not 0.001 <= self.command_period <= 0.5:
            raise ValueError(f"arm.command_period = {self.command_period} s; allowed: [0.001, 0.5]")
        for j, (lo, hi) in enumerate(self.limits):
            if not lo < hi:
                raise ValueError(f"arm.limits[{j}] = [{lo}, {hi}]; need low < high")
            for value in (lo, hi):
                t = self._to_tick(j, value)
                if not 0 <= t <= MAX_TICK:
                    raise ValueError(
                        f"arm.limits[{j}] = {value:.4f} rad maps to tick {t} with offset {self.offsets[j]}; "
                        f"ticks must stay in 0..{MAX_TICK}"
                    )
        check_within_limits(np.asarray(self.rest, dtype=np.float64), self.limits_array, self.joint_names,
                            what="arm.rest")

    @property
    def n_joints(self) -> int:
        return len(self.ids)

    @property
    def limits_array(self) -> np.ndarray:
        """(n, 2) float64 radians."""
        return np.asarray(self.limits, dtype=np.float64)

    def _to_tick(self, j: int, q: float) -> int:
        ticks = self.directions[j] * q * TICKS_PER_REV / (2 * math.pi)
        return int(round(CENTER_TICK + self.offsets[j] + ticks))

    def to_ticks(self, q: np.ndarray) -> list[int]:
        """Joint angles (n,) radians -> raw goal positions (n,) ticks."""
        return [self._to_tick(j, float(v)) for j, v in enumerate(q)]

    def to_radians(self, ticks: Sequence[int]) -> np.ndarray:
        """Raw positions (n,) ticks -> joint angles (n,) float64 radians."""
        t = np.asarray(ticks, dtype=np.float64)
        return (
            np.asarray(self.directions, dtype=np.float64)
            * (t - CENTER_TICK - np.asarray(self.offsets, dtype=np.float64))
            * (2 * math.pi / TICKS_PER_REV)
        )

    def tick_range(self, j: int) -> tuple[int, int]:
        """The configured limits of joint ``j`` as (lowest, highest) raw ticks."""
        a, b = self._to_tick(j, self.limits[j][0]), self._to_tick(j, self.limits[j][1])
        return min(a, b), max(a, b)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["limits"] = [list(lim) for lim in self.limits]
        for key in ("ids", "joint_names", "offsets", "directions", "rest"):
            d[key] = list(d[key])
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> ArmConfig:
        known = set(cls.__dataclass_fields__)
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"unknown arm config keys {unknown}; allowed: {sorted(known)}")
        kw: dict[str, Any] = dict(d)
        for key in ("ids", "offsets", "directions"):
            if key in kw:
                kw[key] = tuple(int(v) for v in kw[key])
        for key in ("joint_names",):
            if key in kw:
                kw[key] = tuple(str(v) for v in kw[key])
        if "rest" in kw:
            kw["rest"] = tuple(float(v) for v in kw["rest"])
        if "limits" in kw:
            kw["limits"] = tuple((float(lo), float(hi)) for lo, hi in kw["limits"])
        return cls(**kw)


def check_within_limits(
    q: np.ndarray, limits: np.ndarray, names: Sequence[str], what: str = "goal"
) -> np.ndarray:
    """Raise ValueError naming the joint, the value and the range unless every q[j] lies in limits[j].

    Args:
        q: (n,) radians.
        limits: (n, 2) radians, inclusive.
    Returns:
        q as a float64 array.
    """
    q = np.asarray(q, dtype=np.float64)
    if q.shape != (len(limits),):
        raise ValueError(f"{what} has shape {tuple(q.shape)}; expected ({len(limits)},) angles in radians")
    for j, value in enumerate(q):
        lo, hi = limits[j]
        if not (lo <= value <= hi):  # also catches NaN
            raise ValueError(
                f"{what} for joint {j} ({names[j]}) = {value:.4f} rad is outside the configured limits "
                f"[{lo:.4f}, {hi:.4f}]"
            )
    return q

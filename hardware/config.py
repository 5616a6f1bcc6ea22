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
RAD_PER_TICK = 2 * math.pi / TICKS_PER_REV
BAUDRATES = (9600, 57600, 115200, 1_000_000, 2_000_000, 3_000_000, 4_000_000)
DEFAULT_LIMITS = ((-math.pi / 2, math.pi / 2),) * 4
PER_SERVO_KEYS = ("joint_names", "offsets", "directions", "limits", "rest")  # one entry per servo of arm.ids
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
    max_velocity: float | tuple[float, ...] = 1.5  # rad/s, one for all joints or one per joint (~86 deg/s)
    max_acceleration: float | tuple[float, ...] = 6.0  # rad/s^2, one for all joints or one per joint
    command_period: float = 0.02  # s between interpolated goals on the wire
    following_error: float = 0.3  # rad a joint may be from the goal on the wire; farther, and not catching up: stop
    read_tolerance: float = 0.05  # rad two position reads of a resting joint agree within (plus its speed limit × dt)

    def __post_init__(self) -> None:
        n = len(self.ids)
        if n == 0:
            raise ValueError("arm.ids is empty; give one Dynamixel ID per joint, e.g. [1, 2, 3, 4]")
        for key in ("max_velocity", "max_acceleration"):
            if isinstance(getattr(self, key), list):
                object.__setattr__(self, key, tuple(getattr(self, key)))
        twice = sorted({i for i in self.ids if self.ids.count(i) > 1})
        if twice:
            raise ValueError(f"arm.ids = {list(self.ids)}: ID {twice[0]} is given more than once; need {n} distinct "
                             "Dynamixel IDs, one per servo")
        if not all(0 <= i <= 252 for i in self.ids):
            raise ValueError(f"arm.ids = {list(self.ids)}; Dynamixel IDs are 0..252")
        wrong = [f"arm.{key} has {len(getattr(self, key))}" for key in PER_SERVO_KEYS if len(getattr(self, key)) != n]
        if wrong:
            raise ValueError(f"arm.ids has {n} servos {list(self.ids)} but {', '.join(wrong)} entries; give one entry "
                             f"per servo in each of arm.{', arm.'.join(PER_SERVO_KEYS)}")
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
        self._check_per_joint("max_velocity", MAX_VELOCITY, "rad/s", " (the XL330-M288's no-load speed)")
        self._check_per_joint("max_acceleration", MAX_ACCELERATION, "rad/s^2", "")
        if not 0.001 <= self.command_period <= 0.5:
            raise ValueError(f"arm.command_period = {self.command_period} s; allowed: [0.001, 0.5]")
        if not 0 < self.read_tolerance <= 0.5:
            raise ValueError(f"arm.read_tolerance = {self.read_tolerance} rad; allowed: (0, 0.5]")
        step = float(self.velocity_limits.max()) * self.command_period  # the largest change of one goal
        if not 1.5 * step <= self.following_error <= math.pi:
            raise ValueError(
                f"arm.following_error = {self.following_error} rad; allowed: [{1.5 * step:.4g}, pi]: at least 1.5 "
                f"goal steps (arm.max_velocity {step / self.command_period:g} rad/s × arm.command_period "
                f"{self.command_period} s = {step:.4g} rad), or a joint that follows would count as stalled; raise "
                "it or lower arm.max_velocity or arm.command_period"
            )
        for j, (lo, hi) in enumerate(self.limits):
            if not lo < hi:
                raise ValueError(f"arm.limits[{j}] ({self.joint_names[j]}) = [{lo}, {hi}]; need low < high (radians)")
            for value in (lo, hi):
                t = self._to_tick(j, value)
                if not 0 <= t <= MAX_TICK:
                    raise ValueError(
                        f"arm.limits[{j}] = {value:.4f} rad maps to tick {t} with offset {self.offsets[j]}; "
                        f"ticks must stay in 0..{MAX_TICK}"
                    )
        check_within_limits(np.asarray(self.rest, dtype=np.float64), self.limits_array, self.joint_names,
                            what="arm.rest")

    def _check_per_joint(self, key: str, upper: float, unit: str, why: str) -> None:
        value = getattr(self, key)
        values = value if isinstance(value, tuple) else (value,)
        if isinstance(value, tuple) and len(value) != len(self.ids):
            raise ValueError(f"arm.{key} has {len(value)} entries; arm.ids has {len(self.ids)} (give one {unit} "
                             "value for every joint, or one per joint)")
        for j, v in enumerate(values):
            if not 0 < v <= upper:  # also catches NaN
                name = f"arm.{key}[{j}]" if isinstance(value, tuple) else f"arm.{key}"
                raise ValueError(f"{name} = {v:g} {unit}; allowed: (0, {upper:g}]{why}")

    @property
    def n_joints(self) -> int:
        return len(self.ids)

    @property
    def velocity_limits(self) -> np.ndarray:
        """(n,) float64 rad/s: ``arm.max_velocity`` of every joint."""
        return np.broadcast_to(np.asarray(self.max_velocity, dtype=np.float64), (self.n_joints,)).copy()

    @property
    def acceleration_limits(self) -> np.ndarray:
        """(n,) float64 rad/s^2: ``arm.max_acceleration`` of every joint."""
        return np.broadcast_to(np.asarray(self.max_acceleration, dtype=np.float64), (self.n_joints,)).copy()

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
        for key in ("max_velocity", "max_acceleration"):
            if isinstance(d[key], tuple):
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
                kw[key] = _numbers(key, kw[key], int)
        if "joint_names" in kw:
            kw["joint_names"] = tuple(str(v) for v in _sequence("joint_names", kw["joint_names"]))
        if "rest" in kw:
            kw["rest"] = _numbers("rest", kw["rest"], float)
        if "limits" in kw:
            pairs = _sequence("limits", kw["limits"])
            kw["limits"] = tuple(_numbers(f"limits[{j}]", pair, float, length=2) for j, pair in enumerate(pairs))
        for key in ("max_velocity", "max_acceleration"):
            value = kw.get(key)
            if isinstance(value, (list, tuple)):
                kw[key] = _numbers(key, value, float)
            elif value is not None:
                kw[key] = _number(key, value, float)
        for key in ("following_error", "read_tolerance"):
            if key in kw:
                kw[key] = _number(key, kw[key], float)
        return cls(**kw)


def _number(key: str, value: Any, kind: type) -> Any:
    """``value`` as an int or a float, or ValueError naming ``arm.<key>``."""
    try:
        if isinstance(value, (bool, list, tuple, dict)):
            raise TypeError
        out = kind(value)
        if kind is int and out != float(value):
            raise ValueError
    except (TypeError, ValueError):
        what = "an integer" if kind is int else "a number"
        raise ValueError(f"arm.{key} must be {what}, got {value!r}") from None
    return out


def _sequence(key: str, value: Any) -> Sequence[Any]:
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence):
        raise ValueError(f"arm.{key} must be a list (one entry per joint), got {value!r}")
    return value


def _numbers(key: str, value: Any, kind: type, length: int | None = None) -> tuple[Any, ...]:
    """``value`` as a tuple of ints or floats, or ValueError naming ``arm.<key>[j]``."""
    items = _sequence(key, value)
    if length is not None and len(items) != length:
        raise ValueError(f"arm.{key} must be [low, high] in radians, got {value!r}")
    return tuple(_number(f"{key}[{j}]", v, kind) for j, v in enumerate(items))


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

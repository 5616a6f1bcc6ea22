"""Which position reads to believe: a joint's read counts only once it is plausible.

A servo's Present Position can come back wrong with a valid CRC (an encoder or bus glitch), so one read is
never taken on trust where it matters. A read of joint ``j`` is *plausible* when it is finite and, while a goal
is held, within ``tolerance`` of that goal (the servo cannot be farther from it than the following error
allows); *confirmed* when, besides, it agrees with the joint's read just before it within ``agreement`` plus
how far the joint may move in between at its speed limit (``velocity * dt``). :class:`PositionReads` collects
the reads of one measurement and says, joint by joint, which value to use; the caller reads again until every
joint has one, and after its last read :meth:`PositionReads.verdict` tells a joint that is really elsewhere
(its reads agree, with each other but not with the goal) from one whose reads do not agree at all.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Verdict:
    """Why some joints have no usable read: ``elsewhere`` (reads agree with each other, not with the goal; at
    ``position``) and ``implausible`` (no two consecutive reads agree), joint indices in order."""

    elsewhere: list[int]
    implausible: list[int]
    position: np.ndarray


class PositionReads:
    """The reads of one measurement: joint angles (n,) rad at times (s), judged as they come.

    Args:
        reference: the goal held, (n,) rad, or None (torque off: nothing to compare with).
        tolerance: how far (rad) a plausible read may be from ``reference``.
        agreement: how far (rad) two consecutive reads of a resting joint may differ.
        velocity: (n,) rad/s, each joint's speed limit (the most a joint moves between two reads is that times
            the time between them).
        confirm: every value must agree with the read before it (always, with no reference).
    """

    def __init__(
        self, reference: np.ndarray | None, tolerance: float, agreement: float, velocity: np.ndarray, confirm: bool,
    ) -> None:
        self.reference = None if reference is None else np.asarray(reference, dtype=np.float64)
        self.tolerance, self.agreement = tolerance, agreement
        self.velocity = np.asarray(velocity, dtype=np.float64)
        self.confirm = confirm or reference is None
        self.values: list[np.ndarray] = []
        self.times: list[float] = []
        self.accepted = np.full(len(self.velocity), np.nan)

    def _agrees(self, k: int) -> np.ndarray:
        """(n,) bool: read ``k`` agrees with read ``k - 1``, joint by joint."""
        if k == 0:
            return np.zeros(len(self.velocity), dtype=bool)
        dt = max(0.0, self.times[k] - self.times[k - 1])
        with np.errstate(invalid="ignore"):
            return np.abs(self.values[k] - self.values[k - 1]) <= self.agreement + self.velocity * dt

    def _plausible(self, k: int) -> np.ndarray:
        q = self.values[k]
        ok = np.isfinite(q)
        if self.reference is not None:
            with np.errstate(invalid="ignore"):
                ok &= np.abs(q - self.reference) <= self.tolerance
        return ok

    def add(self, q: np.ndarray, t: float) -> None:
        """One more read (n,) rad taken at time ``t`` (s)."""
        self.values.append(np.asarray(q, dtype=np.float64).copy())
        self.times.append(float(t))
        k = len(self.values) - 1
        ok = self._plausible(k)
        if self.confirm:
            ok &= self._agrees(k) & (self._plausible(k - 1) if k else False)
        self.accepted = np.where(ok, self.values[k], self.accepted)

    @property
    def done(self) -> bool:
        """Every joint has a value to use."""
        return bool(np.all(np.isfinite(self.accepted)))

    @property
    def value(self) -> np.ndarray:
        """(n,) rad: each joint's latest usable read (NaN where there is none yet)."""
        return self.accepted.copy()

    def verdict(self) -> Verdict:
        """For the joints without a usable value: elsewhere or implausible (see :class:`Verdict`)."""
        missing = np.flatnonzero(~np.isfinite(self.accepted))
        last = self.values[-1]
        agree = self._agrees(len(self.values) - 1) & np.isfinite(last)
        elsewhere = [int(j) for j in missing if agree[j] and self.reference is not None]
        implausible = [int(j) for j in missing if int(j) not in elsewhere]
        return Verdict(elsewhere=elsewhere, implausible=implausible, position=last.copy())

    def history(self, j: int) -> list[float]:
        """Every read of joint ``j``, in order (rad)."""
        return [float(q[j]) for q in self.values]

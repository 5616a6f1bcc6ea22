"""The study's statistics: 95 % intervals by a two-level bootstrap (over seeds, then over test poses within each
seed), intervals of ratios, and the mark a claim gets from an interval.

A cell of the study holds one job per seed, each with one error per test pose. Its estimate is the mean over
seeds of each seed's mean over its poses. One bootstrap replicate draws as many seeds as there are, with
replacement, and for each drawn seed as many of its poses, with replacement (a fresh draw each time a seed is
drawn), and takes the same mean of means; the interval is the 2.5th and 97.5th percentile of the replicates. With
one seed it is the bootstrap over poses alone (the spread between seeds is then unknown, and the report says how
many seeds a cell has); with one number per seed (a job without per-pose errors) it is the bootstrap over seeds
alone; with one number in all there is no interval (NaN).

A ratio of two cells (noisy / clean, ours / ffksm, model / nearest neighbour) is paired when both have the same
seeds and, in each seed, the same number of poses: the jobs of one seed score the same test poses, so a replicate
draws one set of seeds and poses for numerator and denominator alike, which keeps what they share out of the
interval. Otherwise each side is drawn on its own.

Every draw comes from ``numpy.random.default_rng(seed)``: the same input gives the same interval.

Example:
    >>> rng = np.random.default_rng(0)
    >>> iv = mean_interval([rng.normal(1.0, 0.5, 400)])
    >>> round(iv.estimate, 3), bool(iv.lo < 1.0 < iv.hi)
    (0.982, True)
    >>> mark(ratio_interval([np.full(50, 2.0)], [np.ones(50)]), high=1.2)
    'fails'
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

N_BOOT = 2000
LEVEL = 0.95
HOLDS, FAILS, TIE, NO_INTERVAL = "holds", "fails", "tie", "no interval"


class Interval(NamedTuple):
    """An estimate and its interval ``[lo, hi]`` (NaN bounds: no interval)."""

    estimate: float
    lo: float
    hi: float

    @property
    def defined(self) -> bool:
        return math.isfinite(self.lo) and math.isfinite(self.hi)


def _columns(groups: Sequence[np.ndarray]) -> list[np.ndarray]:
    out = [np.asarray(g, dtype=float).reshape(len(g), -1) for g in groups]
    if not out or any(len(g) == 0 for g in out):
        raise ValueError("every seed needs at least one value")
    if len({g.shape[1] for g in out}) != 1:
        raise ValueError("every seed needs the same columns")
    if any(not np.isfinite(g).all() for g in out):
        raise ValueError("bootstrap values must be finite (drop the poses a metric was not scored on)")
    return out


def point_estimate(groups: Sequence[np.ndarray]) -> np.ndarray:
    """The mean over seeds of each seed's mean over poses, per column: (m,) for groups of (n_s, m) arrays."""
    return np.mean([g.mean(axis=0) for g in _columns(groups)], axis=0)


def bootstrap_replicates(groups: Sequence[np.ndarray], n_boot: int = N_BOOT, seed: int = 0) -> np.ndarray:
    """Two-level bootstrap replicates of :func:`point_estimate` (see the module docstring).

    Args:
        groups: one array per seed, (n_s,) or (n_s, m): a value per pose (per column); rows of one seed are
            drawn together, so columns of one pose stay paired.
        n_boot: replicates.
        seed: seeds the draws.

    Returns:
        (n_boot, m) replicates.
    """
    cols = _columns(groups)
    rng = np.random.default_rng(seed)
    n_seeds, m = len(cols), cols[0].shape[1]
    chosen = rng.integers(0, n_seeds, (n_boot, n_seeds))
    total = np.zeros((n_boot, m))
    for slot in range(n_seeds):
        for s, values in enumerate(cols):
            rows = np.flatnonzero(chosen[:, slot] == s)
            if len(rows) == 0:
                continue
            idx = rng.integers(0, len(values), (len(rows), len(values)))
            total[rows] += values[idx].mean(axis=1)
    return total / n_seeds


def _bounds(replicates: np.ndarray, level: float) -> tuple[float, float]:
    tail = (1.0 - level) / 2.0
    lo, hi = np.quantile(replicates, [tail, 1.0 - tail])
    return float(lo), float(hi)


def _informative(groups: Sequence[np.ndarray]) -> bool:
    """More than one number in all: something to resample."""
    return len(groups) > 1 or len(groups[0]) > 1


def mean_interval(
    groups: Sequence[np.ndarray], n_boot: int = N_BOOT, level: float = LEVEL, seed: int = 0
) -> Interval:
    """The estimate and ``level`` interval of a cell's mean from per-seed arrays of per-pose values."""
    estimate = float(point_estimate(groups)[0])
    if not _informative(groups):
        return Interval(estimate, math.nan, math.nan)
    return Interval(estimate, *_bounds(bootstrap_replicates(groups, n_boot, seed)[:, 0], level))


def paired(num: Sequence[np.ndarray], den: Sequence[np.ndarray]) -> bool:
    """Whether two cells' per-seed arrays pair up (same seeds in the same order, same poses per seed)."""
    return len(num) == len(den) and all(len(a) == len(b) for a, b in zip(num, den, strict=True))


def ratio_interval(
    num: Sequence[np.ndarray], den: Sequence[np.ndarray], n_boot: int = N_BOOT, level: float = LEVEL,
    seed: int = 0, pair: bool = True,
) -> Interval:
    """The ratio of two cells' estimates and its ``level`` interval; paired draws when ``pair`` and
    :func:`paired` (the arrays of seed ``k`` of both sides then hold the same poses in the same order: the caller
    says so with ``pair``), else each side drawn on its own."""
    top, bottom = float(point_estimate(num)[0]), float(point_estimate(den)[0])
    estimate = top / bottom if bottom != 0 else math.nan
    if not (_informative(num) or _informative(den)) or bottom == 0:
        return Interval(estimate, math.nan, math.nan)
    if pair and paired(num, den):
        both = [np.stack([np.asarray(a, float), np.asarray(b, float)], axis=1) for a, b in zip(num, den, strict=True)]
        reps = bootstrap_replicates(both, n_boot, seed)
        ratios = reps[:, 0] / reps[:, 1]
    else:
        ratios = bootstrap_replicates(num, n_boot, seed)[:, 0] / bootstrap_replicates(den, n_boot, seed + 1)[:, 0]
    ratios = ratios[np.isfinite(ratios)]
    if len(ratios) < n_boot // 2:  # the denominator was 0 in most replicates
        return Interval(estimate, math.nan, math.nan)
    return Interval(estimate, *_bounds(ratios, level))


def mark(interval: Interval, low: float = -math.inf, high: float = math.inf) -> str:
    """A claim that the value lies in ``[low, high]``, judged by its interval: ``holds`` (the whole interval
    inside), ``fails`` (the whole interval outside), ``tie`` (it straddles a bound: not settled at this level),
    ``no interval`` (one number in all: nothing to judge by).

    Example:
        >>> mark(Interval(1.1, 1.05, 1.15), high=1.2), mark(Interval(1.3, 1.1, 1.5), high=1.2)
        ('holds', 'tie')
    """
    if not interval.defined:
        return NO_INTERVAL
    if low <= interval.lo and interval.hi <= high:
        return HOLDS
    if interval.hi < low or interval.lo > high:
        return FAILS
    return TIE


__all__ = ["FAILS", "HOLDS", "LEVEL", "NO_INTERVAL", "N_BOOT", "TIE", "Interval", "bootstrap_replicates", "mark",
           "mean_interval", "paired", "point_estimate", "ratio_interval"]

"""Timing shared by the benchmarks: the best of a few runs, without autograd (as at inference)."""

from __future__ import annotations

import time

import torch


def timed(f, y: torch.Tensor, budget_s: float = 1.0, max_runs: int = 5) -> tuple[torch.Tensor, float]:
    """Output and images/s of ``f`` on the batch ``y``: the fastest of up to ``max_runs`` runs, repeated while the
    runs so far took under ``budget_s`` (a shared machine only ever slows a run down; a filter slower than the
    budget runs once). Ours and the references are timed alike."""
    best, spent, runs = float("inf"), 0.0, 0
    with torch.no_grad():
        while runs == 0 or (runs < max_runs and spent < budget_s):
            t = time.perf_counter()
            out = f(y)
            dt = time.perf_counter() - t
            best, spent, runs = min(best, dt), spent + dt, runs + 1
    return out, y.shape[0] / best

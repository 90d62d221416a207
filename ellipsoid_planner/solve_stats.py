"""
Solve-time statistics of a running planner: counters, a recent window and periodic summaries.

The node logs a summary every ``log_period`` seconds and publishes the recent window on
``/diagnostics``; both come from here so the numbers are the same wherever they are shown.
"""
from __future__ import annotations

import collections

import numpy as np

RECENT_SOLVES = 200   # solves in the diagnostics window


class SolveStats:
    """
    Count solves and failures and keep their times [ms].

    :param now: the time the first summary period starts [s].
    """

    def __init__(self, now: float = 0.0) -> None:
        self.solves = 0
        self.failures = 0
        self.recent_ms: collections.deque[float] = collections.deque(maxlen=RECENT_SOLVES)
        self._period_ms: list[float] = []
        self._period_start = now

    def add(self, solve_ms: float, ok: bool) -> None:
        """Record one solve."""
        self.solves += 1
        self.failures += int(not ok)
        self._period_ms.append(solve_ms)
        self.recent_ms.append(solve_ms)

    def summary(self, now: float, log_period: float) -> str | None:
        """Return the summary line when ``log_period`` [s] has passed since the last, else None."""
        if now - self._period_start < log_period or not self._period_ms:
            return None
        times = np.asarray(self._period_ms)
        self._period_ms.clear()
        self._period_start = now
        return (f'MPC {times.size} solves: median {np.median(times):.1f} ms, '
                f'p95 {np.percentile(times, 95):.1f} ms, {self.failures} failures in total')


def describe_solve(result) -> str:
    """Return the one-line account of an ``MpcResult`` (``debug_solves``)."""
    return (f'solve {result.status} {result.solve_ms:.1f} ms, {result.iterations} it, '
            f'{result.n_obstacles_used} ellipses, F=({result.force[0]:.2f}, '
            f'{result.force[1]:.2f}) N, max slack {result.max_slack:.3g}')

"""Sliding-window solve statistics of a controller (what an operator watches)."""

from __future__ import annotations

from collections import Counter, deque
from dataclasses import dataclass
from typing import Any

import numpy as np

WINDOW = 300
"""Solves kept for the percentiles: 30 s at 10 Hz."""
BUCKETS = (0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.08, 0.1, 0.2, 0.5, 1.0)
"""Upper bounds [s] of the solve-time histogram (since start); +Inf is implied."""


def spread(times: Any) -> dict[str, float]:
    """Median, p95 and max of some solve times (a benchmark entry's ``solve_ms``)."""
    values = np.asarray(times, dtype=float)
    return {
        "median": float(np.median(values)),
        "p95": float(np.percentile(values, 95)),
        "max": float(np.max(values)),
    }


@dataclass(frozen=True)
class StatsSnapshot:
    """Solve times [s] over the window and counters since start."""

    window: int
    median: float
    p95: float
    max: float
    solves: int
    deadline_misses: int
    fallbacks: int
    rejected: dict[str, int]
    bucket_counts: tuple[int, ...]
    """cumulative solves at or below each of :data:`BUCKETS` since start"""
    total_seconds: float
    """sum of every solve time since start"""


class SolveStats:
    """Keep the last ``window`` solve times and count misses, fallbacks and rejections."""

    def __init__(self, window: int = WINDOW) -> None:
        self._times: deque[float] = deque(maxlen=window)
        self.solves = 0
        self.deadline_misses = 0
        self.fallbacks = 0
        self.rejected: Counter[str] = Counter()
        self._buckets = [0] * len(BUCKETS)
        self._total = 0.0

    def record(self, solve_time: float, missed_deadline: bool, fallback: bool) -> None:
        """Record one solve."""
        self._times.append(solve_time)
        self.solves += 1
        self._total += solve_time
        for index, bound in enumerate(BUCKETS):
            if solve_time <= bound:
                self._buckets[index] += 1
        self.deadline_misses += int(missed_deadline)
        self.fallbacks += int(fallback)

    def reject(self, reason: str) -> None:
        """Count one rejected input message."""
        self.rejected[reason] += 1

    def snapshot(self) -> StatsSnapshot:
        """Return the current statistics (NaN percentiles before the first solve)."""
        times = np.asarray(self._times, dtype=float)
        if times.size == 0:
            median = p95 = worst = float("nan")
        else:
            median = float(np.median(times))
            p95 = float(np.percentile(times, 95))
            worst = float(times.max())
        return StatsSnapshot(
            window=int(times.size),
            median=median,
            p95=p95,
            max=worst,
            solves=self.solves,
            deadline_misses=self.deadline_misses,
            fallbacks=self.fallbacks,
            rejected=dict(self.rejected),
            bucket_counts=tuple(self._buckets),
            total_seconds=self._total,
        )


class MissReport:
    """Decide when to log deadline misses: at once for the first, then at most once a period.

    A controller that misses its budget every step must say so without flooding its log:
    each report counts the misses since the previous one.
    """

    def __init__(self, period: float = 10.0) -> None:
        self.period = period
        self._reported = 0
        self._last: float | None = None

    def due(self, now: float, misses: int) -> int | None:
        """Return the misses since the last report when one is due at ``now``, else None."""
        fresh = misses - self._reported
        if fresh <= 0 or (self._last is not None and now - self._last < self.period):
            return None
        self._last, self._reported = now, misses
        return fresh

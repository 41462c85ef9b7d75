"""The stepped clock of ``--use-sim-time``: a controller steps on its agents' odometry. Pure.

With a simulation that holds its physics until every command of the current control tick
has arrived (`sim.runner.SimConfig.cloud_period`), wall time means nothing to the loop: the
controller's clock is the odometry stamps (the simulation's time, as ROS's ``use_sim_time``
takes the time from ``/clock``). It steps once per control tick, when the odometry of every
one of its agents has reached that tick, at the newest stamp, so a slow machine flies the
same steps later instead of skipping or cutting them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

TOLERANCE = 1e-6
"""Fraction of a period a stamp may fall short of a tick and still count as on it (the
simulation's clock is a sum of physics steps, so a tick at 0.3 s may read 0.29999999)."""


def reached_tick(stamps: Sequence[float], period: float) -> int | None:
    """Return the index of the latest control tick (``k * period``) that the odometry of every
    agent has reached, or None while some agent has none."""
    if not stamps or not all(math.isfinite(stamp) for stamp in stamps):
        return None
    return math.floor(min(stamps) / period + TOLERANCE)


def due_tick(stamps: Sequence[float], period: float, last: int | None) -> int | None:
    """Return the tick to step at now, or None: one that every agent reached and that is
    newer than ``last`` (the tick stepped last; None before the first)."""
    tick = reached_tick(stamps, period)
    if tick is None or (last is not None and tick <= last):
        return None
    return tick

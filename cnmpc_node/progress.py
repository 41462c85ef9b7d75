"""No-progress (jam) detection of a controller: its agents stopped getting closer to their goals.

A jammed crowd is invisible in the solve statistics: the solver keeps "converging" to a plan
that holds an agent 1.5 m from its goal (notes, December 2026). The monitor watches what a
user would: the distance still to go, summed over the agents that have not arrived. When it
has not shrunk by ``min_gain`` for ``window`` seconds while some agent is still away, the
controller reports itself stalled (status and metrics) until it moves again or its
references change.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cnmpc_node.model import FloatArray

WINDOW = 5.0
"""Seconds without progress before a controller says it is stalled: crossings that go
round (a roundabout) were seen to add distance for 1-2 s, jams hold for tens of seconds."""
MIN_GAIN = 0.1
"""Metres the summed remaining distance must shrink by to count as progress."""
ARRIVED = 0.2
"""An agent within this distance [m] of its reference has arrived (no distance to go)."""


UNJAM_AFTER = 1.0
"""Seconds without progress after which agents still away from their goals are sent to
alternating heights (:func:`unjam_references`): a planar crowd that stopped can then pass
over and under, which the 3D separating planes allow."""
UNJAM_HEIGHT = 0.45
"""Height offset [m] of the alternating layers: 0.9 m between neighbours, above ``R``."""
UNJAM_HOLD = 2.0
"""Seconds the layers stay after progress resumed, so the agents finish passing."""
UNJAM_FLOOR = 0.5
"""Lowest reference altitude [m] a layer may ask for."""


@dataclass(frozen=True)
class ProgressSnapshot:
    stalled: bool
    no_progress_seconds: float
    """Seconds since the distance to go last shrank by ``MIN_GAIN`` (0 when all arrived)."""
    stalls: int
    """Times the controller entered the stalled state since start."""
    remaining_m: float
    """Summed distance [m] still to go beyond ``ARRIVED``."""


class ProgressMonitor:
    """Track the distance still to go and tell when it stopped shrinking."""

    def __init__(
        self, window: float = WINDOW, min_gain: float = MIN_GAIN, arrived: float = ARRIVED
    ) -> None:
        self.window = window
        self.min_gain = min_gain
        self.arrived = arrived
        self._best = math.inf
        self._since: float | None = None
        self._goals: FloatArray | None = None
        self._remaining = 0.0
        self._now = 0.0
        self.stalls = 0
        self._stalled = False

    def update(self, now: float, positions: FloatArray, goals: FloatArray) -> ProgressSnapshot:
        """Record the agents' positions (agents, 3) and goals (agents, 3) at ``now`` [s]."""
        if self._goals is None or self._goals.shape != goals.shape:
            moved = True
        else:
            moved = bool(np.any(np.linalg.norm(goals - self._goals, axis=1) > self.arrived))
        if moved:
            self._goals = goals.copy()
            self._best = math.inf
            self._since = now
        distance = np.linalg.norm(positions - goals, axis=1)
        self._remaining = float(np.sum(np.maximum(distance - self.arrived, 0.0)))
        self._now = now
        if self._remaining <= 0.0 or self._remaining < self._best - self.min_gain:
            self._best = self._remaining
            self._since = now
        since = now if self._since is None else self._since
        stalled = self._remaining > 0.0 and now - since >= self.window
        self.stalls += int(stalled and not self._stalled)
        self._stalled = stalled
        return self.snapshot()

    def snapshot(self) -> ProgressSnapshot:
        waiting = 0.0 if self._remaining <= 0.0 or self._since is None else self._now - self._since
        return ProgressSnapshot(self._stalled, waiting, self.stalls, self._remaining)


class Unjammer:
    """Offset the references of agents that are still away into alternating height layers
    while the controller makes no progress (and ``UNJAM_HOLD`` after), then give them back.

    Measured: planar crowds (a 14-agent dense grid) sometimes stop with every solve
    'converged' (a stationary point of the corridor problem, the notes' jam); the layers
    change the problem so that the agents pass over and under each other.

    Once every agent still away sits on its layer, the layers are what holds it away: they
    are given back at once, and the remedy acts again only after progress resumed. Without
    that an agent that made no progress for a reason no layer cures (it waited on the
    ground, not yet flown by this controller) was held on its layer for good: no progress
    there re-armed the layers at every step.
    """

    def __init__(self) -> None:
        self._until = -float("inf")
        self._spent = False
        """the layers were given back without progress since: wait for progress first"""
        self.active = False

    def references(
        self, now: float, refs: FloatArray, positions: FloatArray, progress: ProgressSnapshot
    ) -> FloatArray:
        """Return the references (agents, 8) to solve for at ``now``."""
        stuck = progress.no_progress_seconds >= UNJAM_AFTER and progress.remaining_m > 0.0
        if not stuck:
            self._spent = False
        elif not self._spent:
            self._until = now + UNJAM_HOLD
        self.active = now <= self._until
        if not self.active:
            return refs
        away = np.linalg.norm(positions - refs[:, :3], axis=1) > ARRIVED
        sign = np.where(np.arange(len(refs)) % 2 == 0, 1.0, -1.0)
        out = refs.copy()
        out[:, 2] = np.where(
            away, np.maximum(refs[:, 2] + sign * UNJAM_HEIGHT, UNJAM_FLOOR), refs[:, 2]
        )
        on_layer = np.linalg.norm(positions - out[:, :3], axis=1) <= ARRIVED
        if stuck and np.all(on_layer[away]):
            self._until, self._spent, self.active = -float("inf"), True, False
            return refs
        return out

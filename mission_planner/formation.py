"""Where each agent should be: hover points above the start grid, and swaps between them.

Pure. The start grid is the simulator's (`sim.swarm.Grid`: agent i in row (i-1) // columns,
column (i-1) % columns, `spacing` apart); hovering straight above it keeps every pair as far
apart as on the ground, so growing the fleet never sends agents across each other. A *swap*
exchanges the targets of two agents, which sends them head-on through each other's path:
what the NMPC's collision constraint is for. `Crossing` schedules swaps for a whole fleet.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Collection, Iterable, Mapping
from dataclasses import dataclass

Point = tuple[float, float, float]


@dataclass(frozen=True)
class Formation:
    """The hover grid: the simulator's start grid lifted to ``altitude``."""

    altitude: float = 1.0
    """m above the ground."""
    spacing: float = 1.5
    """m between neighbouring agents (the simulator's start spacing)."""
    columns: int = 5

    def hover_point(self, agent_id: int) -> Point:
        """Return the point above agent ``agent_id``'s start position."""
        row, column = divmod(agent_id - 1, self.columns)
        return column * self.spacing, row * self.spacing, self.altitude

    def hover_points(self, agent_ids: Iterable[int]) -> dict[int, Point]:
        """Return every agent's hover point."""
        return {agent_id: self.hover_point(agent_id) for agent_id in agent_ids}


def swapped(points: Mapping[int, Point], first: int, second: int) -> dict[int, Point]:
    """Return ``points`` with the targets of ``first`` and ``second`` exchanged (if both fly)."""
    result = dict(points)
    if first in result and second in result:
        result[first], result[second] = points[second], points[first]
    return result


def always_together(first: int, second: int) -> bool:
    """Treat every pair as flown by one controller (no assignment known)."""
    return True


@dataclass(frozen=True)
class Crossing:
    """Neighbours in a grid row exchange places, rows taking turns, so every agent crosses.

    Time since take-off is cut into steps of ``step_seconds``: even steps everyone is home;
    at step 1 (mod 4) the even rows' pairs (columns 0-1, 2-3, ...) are swapped, at step 3
    (mod 4) the odd rows'. Neighbouring rows never move at once: an agent leaving its row's
    line to pass its partner never meets a moving agent of the next row. A pair is swapped
    only when one controller flies both (``together``): a CNMPC avoids collisions among its
    own agents only, so two controllers' agents must never be sent across each other.
    """

    step_seconds: float = 6.0
    columns: int = 5

    def pairs(
        self,
        agents: Collection[int],
        elapsed: float,
        together: Callable[[int, int], bool] = always_together,
    ) -> list[tuple[int, int]]:
        """Return the pairs swapped ``elapsed`` seconds after take-off."""
        step = int(elapsed // self.step_seconds) if elapsed >= 0 else 0
        if step % 2 == 0:
            return []
        moving_rows = (step // 2) % 2
        found = []
        for agent in sorted(agents):
            row, column = divmod(agent - 1, self.columns)
            partner = agent + 1
            if (
                row % 2 == moving_rows
                and column % 2 == 0
                and column + 1 < self.columns
                and partner in agents
                and together(agent, partner)
            ):
                found.append((agent, partner))
        return found

    def may_cross(self, elapsed: float, joined: float) -> bool:
        """Say whether an agent anchored ``joined`` seconds after take-off may be swapped
        ``elapsed`` seconds after it: only in a step that began at least half a step after it
        joined, so that an agent that joined in flight climbs to its anchor before it crosses
        (a climb and a swap at once sent one 1.3 m out of its row, 0.36 m from another
        controller's agent)."""
        step = int(elapsed // self.step_seconds) if elapsed >= 0 else 0
        return joined <= (step - 0.5) * self.step_seconds

    def began_before(self, elapsed: float, instant: float) -> bool:
        """Say whether the step ``elapsed`` seconds after take-off began before ``instant``
        (seconds after take-off too)."""
        step = int(elapsed // self.step_seconds) if elapsed >= 0 else 0
        return step * self.step_seconds < instant

    def home_step_since(self, elapsed: float, instant: float) -> bool:
        """Say whether a step in which every agent is home began at or after ``instant`` and
        no later than the step ``elapsed`` seconds after take-off (both after take-off)."""
        step = int(elapsed // self.step_seconds) if elapsed >= 0 else 0
        first = max(0, math.ceil(instant / self.step_seconds - 1e-9))
        first += first % 2
        return step >= first

    def home_at(self, elapsed: float) -> bool:
        """Say whether every agent is (heading) home ``elapsed`` seconds after take-off."""
        return int(max(elapsed, 0.0) // self.step_seconds) % 2 == 0

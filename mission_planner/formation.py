"""Where each agent should be: hover points above the start grid, and swaps between them.

Pure. The start grid is the simulator's (`sim.swarm.Grid`: agent i in row (i-1) // columns,
column (i-1) % columns, `spacing` apart); hovering straight above it keeps every pair as far
apart as on the ground, so growing the fleet never sends agents across each other. A *swap*
exchanges the targets of two agents, which sends them head-on through each other's path:
what the NMPC's collision constraint is for.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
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

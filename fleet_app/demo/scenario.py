"""The demo's mission as a function of time: how many agents fly in each phase. Pure.

Time is mission time: 0 when the first controller has taken its agents over. Each phase
flies ``schedule[k]`` agents (1..n) for ``phase_seconds``; the fleet grows (or shrinks) at
each phase start, as in the paper's 4 -> 7 -> 10. Where the agents fly is the mission
planner's (`mission_planner.mission.Mission`, taken off at once): each hovers above its
start cell, and neighbours exchange places head-on in turns (`Crossing`), one turn in the
second half of every phase, so that the fleet changes while every agent is home.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from mission_planner.formation import Crossing, Formation
from mission_planner.mission import Mission

MAX_AGENTS = 100


class ScenarioError(ValueError):
    """A scenario setting out of range; the message names the flag."""


@dataclass(frozen=True)
class Scenario:
    """Agent counts per phase, phase length and the hover grid."""

    schedule: tuple[int, ...] = (4, 7, 10)
    phase_seconds: float = 20.0
    formation: Formation = field(default_factory=Formation)

    def validate(self) -> None:
        """Raise ScenarioError naming the first bad setting."""
        if not self.schedule or any(not 1 <= n <= MAX_AGENTS for n in self.schedule):
            raise ScenarioError(f"--schedule: every count must be 1..{MAX_AGENTS}")
        if not 4.0 <= self.phase_seconds <= 3600.0:
            raise ScenarioError("--phase-seconds: must be 4..3600 s")

    @property
    def duration(self) -> float:
        """Return the mission's length [s]."""
        return len(self.schedule) * self.phase_seconds

    def phase(self, time: float) -> int:
        """Return the index of the phase at mission time ``time`` (the last one after the end)."""
        return min(max(int(time // self.phase_seconds), 0), len(self.schedule) - 1)

    def agents(self, phase: int) -> tuple[int, ...]:
        """Return the agents flying in ``phase``."""
        return tuple(range(1, self.schedule[phase] + 1))

    def mission(self) -> Mission:
        """Return the planner's mission, airborne: home in the first half of each phase,
        a crossing turn (even rows, then odd rows, ...) in the second half."""
        mission = Mission(
            altitude=self.formation.altitude,
            crossing=Crossing(self.phase_seconds / 2, self.formation.columns),
        )
        mission.command("takeoff")
        return mission

"""The demo's mission as a function of time: how many agents fly, and where each should be.

Pure. Time is mission time: 0 when the first controller has taken its agents over. Each
phase flies ``schedule[k]`` agents (1..n) for ``phase_seconds``; the fleet grows (or shrinks)
at each phase start, as in the paper's 4 -> 7 -> 10. In the second half of every phase the
agents of ``swap`` exchange places head-on, and they swap back at the next phase start.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from mission_planner.formation import Formation, Point, swapped

MAX_AGENTS = 100


class ScenarioError(ValueError):
    """A scenario setting out of range; the message names the flag."""


@dataclass(frozen=True)
class Scenario:
    """Agent counts per phase, phase length and the pair that swaps."""

    schedule: tuple[int, ...] = (4, 7, 10)
    phase_seconds: float = 20.0
    swap: tuple[int, int] = (1, 2)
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

    def targets(self, time: float) -> dict[int, Point]:
        """Return every flying agent's target point at mission time ``time``."""
        phase = self.phase(time)
        points = self.formation.hover_points(self.agents(phase))
        into_phase = time - phase * self.phase_seconds
        if time >= 0 and into_phase >= self.phase_seconds / 2:
            return swapped(points, *self.swap)
        return points

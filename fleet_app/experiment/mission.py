"""The experiment's mission as a function of mission time. Pure.

Take-off happens as each agent's controller takes it over; then each phase flies
``schedule[k]`` agents for ``phase_seconds`` (the paper's 4 -> 7 -> 10), and a final
``land_seconds`` brings every agent down under its hover point. Within a phase, time is cut
into five steps of ``phase_seconds / 5`` and the planner's `Crossing` moves the agents:
home, even rows' neighbours swapped, home, odd rows' swapped, home. A phase therefore starts
and ends with every agent settled at home, so the fleet changes (and agents migrate between
controllers) while nobody is crossing; pairs straddling two controllers are never swapped.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from mission_planner.formation import Crossing, Formation, Point, always_together, swapped

STEPS_PER_PHASE = 5


class MissionError(ValueError):
    """A mission setting out of range; the message names the flag."""


@dataclass(frozen=True)
class ExperimentMission:
    """Agent counts per phase, their lengths, the hover grid and the landing."""

    schedule: tuple[int, ...] = (4, 7, 10)
    phase_seconds: float = 30.0
    land_seconds: float = 10.0
    formation: Formation = field(default_factory=Formation)

    def validate(self) -> None:
        """Raise MissionError naming the first bad setting."""
        if not self.schedule or any(not 1 <= n <= 100 for n in self.schedule):
            raise MissionError("--schedule: every count must be 1..100")
        if not 10.0 <= self.phase_seconds <= 3600.0:
            raise MissionError("--phase-seconds: must be 10..3600 s")
        if not 0.0 <= self.land_seconds <= 120.0:
            raise MissionError("--land-seconds: must be 0..120 s")

    @property
    def crossing(self) -> Crossing:
        """Return the planner's crossing pattern with this mission's step."""
        return Crossing(self.phase_seconds / STEPS_PER_PHASE, self.formation.columns)

    @property
    def flight_seconds(self) -> float:
        """Return the length of the phases (landing excluded) [s]."""
        return len(self.schedule) * self.phase_seconds

    @property
    def duration(self) -> float:
        """Return the whole mission's length [s]."""
        return self.flight_seconds + self.land_seconds

    def phase(self, time: float) -> int:
        """Return the phase at mission time ``time`` (the last one during the landing)."""
        return min(max(int(time // self.phase_seconds), 0), len(self.schedule) - 1)

    def agents(self, phase: int) -> tuple[int, ...]:
        """Return the agents flying in ``phase``."""
        return tuple(range(1, self.schedule[phase] + 1))

    def landing(self, time: float) -> bool:
        """Say whether the fleet is landing at ``time``."""
        return time >= self.flight_seconds

    def targets(
        self, time: float, together: Callable[[int, int], bool] = always_together
    ) -> dict[int, Point]:
        """Return every flying agent's target at mission time ``time``."""
        phase = self.phase(time)
        points = self.formation.hover_points(self.agents(phase))
        if self.landing(time):
            return {a: (x, y, 0.0) for a, (x, y, _) in points.items()}
        into = max(time, 0.0) - phase * self.phase_seconds
        if into < (STEPS_PER_PHASE - 1) * self.crossing.step_seconds:
            for first, second in self.crossing.pairs(points, into, together):
                points = swapped(points, first, second)
        return points

    def migration_times(self) -> list[float]:
        """Return the mission times at which the fleet changes (every phase after the first)."""
        return [k * self.phase_seconds for k in range(1, len(self.schedule))]

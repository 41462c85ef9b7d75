"""One lockstep flight's solve times, each the median of the same solve timed in repeats. Pure.

A scenario file flown in lockstep with a budget its solves never reach is deterministic: the
plant waits for every solve, so the same solves happen whatever they cost. What a solve's
wall time says about the solver is then blurred only by the machine: on a shared 2-core
machine one preemption in the two or three solves that make a 45-solve flight's p95 moves
that p95 by half. Flying the file again gives the same solves timed again; the median of
each solve's times keeps what the solver costs and drops what happened to it once.

Flights that differ in anything but time (a deadline reached, a rule that reads the clock)
are not repeats of one flight: then the first flight's own times are kept, and it says so.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from cnmpc_node.stats import spread

if TYPE_CHECKING:
    from cnmpc_node.closed_loop import ClosedLoopResult


def same_flight(first: ClosedLoopResult, other: ClosedLoopResult) -> bool:
    """Whether two flights made the same solves and flew the same path (times aside)."""
    return (
        first.iterations == other.iterations
        and first.statuses == other.statuses
        and first.fallbacks == other.fallbacks
        and first.reach_time == other.reach_time
        and len(first.positions) == len(other.positions)
        and all(np.array_equal(a, b) for a, b in zip(first.positions, other.positions, strict=True))
        and [m[0] for m in first.migrations] == [m[0] for m in other.migrations]
    )


def median_flight(flights: Sequence[ClosedLoopResult]) -> ClosedLoopResult | None:
    """The first flight with every solve's wall and CPU time (and every hand-over's first
    solve) the median over ``flights``; None when the flights are not all the same flight."""
    first = flights[0]
    if not all(same_flight(first, other) for other in flights[1:]):
        return None
    solve_times = np.median([f.solve_times for f in flights], axis=0)
    cpu_times = np.median([f.cpu_times for f in flights], axis=0)
    migrations = [
        (
            step,
            float(np.median([f.migrations[i][1] for f in flights])),
            float(np.median([f.migrations[i][2] for f in flights])),
        )
        for i, (step, _, _) in enumerate(first.migrations)
    ]
    return dataclasses.replace(
        first,
        solve_times=[float(t) for t in solve_times],
        cpu_times=[float(t) for t in cpu_times],
        migrations=migrations,
    )


@dataclass(frozen=True)
class Repeated:
    """A flight flown up to R times: ``result`` is timed by the medians when ``identical``."""

    result: ClosedLoopResult
    flights: list[ClosedLoopResult]
    identical: bool

    def summary(self) -> dict[str, Any]:
        """What a bench entry says of its repeats (the first flight's own times included)."""
        own = np.asarray(self.flights[0].solve_times[1:] or self.flights[0].solve_times) * 1e3
        return {
            "flights": len(self.flights),
            "identical": self.identical,
            "first_flight_solve_ms": spread(own),
        }


def fly_repeated(fly: Callable[[], ClosedLoopResult], repeats: int) -> Repeated:
    """Fly ``repeats`` times, or once when the first flight reached a deadline (its path then
    depends on its solve times); time the solves by their medians if the flights agree."""
    return fly_rounds([fly], [repeats])[0]


def fly_rounds(
    flies: Sequence[Callable[[], ClosedLoopResult]],
    rounds: Sequence[int],
    before_flight: Callable[[int], None] | None = None,
) -> list[Repeated]:
    """Fly every flight once per round: flight ``i`` in the first ``rounds[i]`` rounds (at
    least one), and only in the first when that flight reached a deadline (:func:`may_repeat`).
    ``before_flight(i)`` is called before each flight. A slow phase of the machine lasting
    seconds then falls on one round of many flights, not on every repeat of one."""
    flown: list[list[ClosedLoopResult]] = [[] for _ in flies]
    for round_ in range(max([1, *rounds])):
        for i, fly in enumerate(flies):
            if round_ and (round_ >= rounds[i] or not may_repeat(flown[i][0])):
                continue
            if before_flight is not None:
                before_flight(i)
            flown[i].append(fly())
    return [repeated_from(flights) for flights in flown]


def may_repeat(first: ClosedLoopResult) -> bool:
    """Whether a flight can be flown again as the same flight: it reached no deadline (a
    flight that did took a path its solve times chose)."""
    return first.deadline_misses == 0


def repeated_from(flights: list[ClosedLoopResult]) -> Repeated:
    """The flights of one file and solver, timed by their medians if they agree."""
    timed = median_flight(flights) if len(flights) > 1 else flights[0]
    return Repeated(timed or flights[0], flights, timed is not None)

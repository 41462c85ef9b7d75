"""The experiment's pass/fail checks, from the record and the simulator's flight record. Pure.

Like `fleet demo`'s: every phase flown, every agent arrived at the end of each phase, no pair
closer than rSafe at the simulator's recorded rate, no failsafe, and no control cycle missed
by the agents that migrated, around each migration.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fleet_app.experiment.record import ExperimentRecord

ARRIVAL_TOLERANCE_M = 0.2
ARRIVAL_WINDOW_S = 1.0
"""An agent has arrived when its error stayed under the tolerance over the phase's last second."""
MIGRATION_WINDOW_S = (2.0, 5.0)
"""Seconds before and after a migration in which a migrated agent's command gaps are counted."""
FAILSAFE_MODES = ("hold", "land")


def arrivals(record: ExperimentRecord) -> list[dict[str, Any]]:
    """Return, per phase, each agent's worst error over its last second (NaN: not flying)."""
    rows = []
    time = record.tracking.time
    for phase in record.phases:
        window = [i for i, t in enumerate(time) if phase.end - ARRIVAL_WINDOW_S <= t < phase.end]
        worst = {}
        for agent in range(1, phase.agents + 1):
            errors = [record.tracking.error.get(agent, [math.nan] * len(time))[i] for i in window]
            finite = [e for e in errors if math.isfinite(e)]
            worst[agent] = max(finite) if finite else math.nan
        rows.append({"agents": phase.agents, "end": phase.end, "worst_error_m": worst})
    return rows


def missed_cycles(
    commands: NDArray[Any],
    agents: Sequence[int],
    around: float,
    sampling_time: float,
) -> int:
    """Return the control periods missed by ``agents`` near sim time ``around``.

    ``commands`` is the flight record's (time, agent, ...) table of applied commands; a gap of
    more than 1.5 periods between two commands of one agent counts as the periods it skipped.
    """
    before, after = MIGRATION_WINDOW_S
    missed = 0
    for agent in agents:
        times = np.sort(commands[commands[:, 1] == agent, 0])
        times = times[(times >= around - before) & (times <= around + after)]
        gaps = np.diff(times)
        missed += int(sum(round(g / sampling_time) - 1 for g in gaps if g > 1.5 * sampling_time))
    return missed


def largest_gap(commands: NDArray[Any], agents: Sequence[int], around: float) -> float:
    """Return the longest time [s] between two applied commands of one of ``agents`` near
    sim time ``around`` (the window of `missed_cycles`)."""
    before, after = MIGRATION_WINDOW_S
    largest = 0.0
    for agent in agents:
        times = np.sort(commands[commands[:, 1] == agent, 0])
        times = times[(times >= around - before) & (times <= around + after)]
        if len(times) > 1:
            largest = max(largest, float(np.max(np.diff(times))))
    return largest


def failsafe_events(arrays: dict[str, NDArray[Any]]) -> list[dict[str, Any]]:
    """Return every change into a failsafe mode in the flight record."""
    events = zip(
        arrays["event_time"],
        arrays["event_agent"],
        arrays["event_kind"],
        arrays["event_detail"],
        strict=True,
    )
    return [
        {"time": float(t), "agent": int(a), "change": str(d)}
        for t, a, k, d in events
        if k == "mode" and str(d).split("->")[-1] in FAILSAFE_MODES
    ]


def checks(
    record: ExperimentRecord,
    schedule: Sequence[int],
    flown: Sequence[tuple[int, float]],
    min_distance: float,
    r_safe: float,
    failsafe: list[dict[str, Any]],
    migration_misses: list[int],
) -> dict[str, bool]:
    """Return each check's verdict.

    ``flown`` is (agents, mission time) of every change the controllers completed: a phase
    was flown when its agent count was taken over before the phase ended.
    """
    arrived = arrivals(record)
    ends = [phase.end for phase in record.phases]
    return {
        "every_phase_flown": len(flown) == len(schedule)
        and all(
            agents == count and at < end
            for (agents, at), count, end in zip(flown, schedule, ends, strict=False)
        ),
        "every_agent_arrived": bool(arrived)
        and all(
            math.isfinite(e) and e <= ARRIVAL_TOLERANCE_M
            for row in arrived
            for e in row["worst_error_m"].values()
        ),
        "separation_kept": math.isfinite(min_distance) and min_distance >= r_safe,
        "no_failsafe": not failsafe,
        "no_missed_cycles_at_migrations": all(m == 0 for m in migration_misses),
    }

"""The experiment's pass/fail checks, from the record and the simulator's flight record. Pure.

Like `fleet demo`'s: every phase flown, every agent arrived at the end of each phase, no pair
closer than rSafe at the simulator's recorded rate, no failsafe, and no control cycle missed
by the agents that migrated, around each migration.
"""

from __future__ import annotations

import itertools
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


def _agent_commands(commands: NDArray[Any], agent: int, generation: int) -> NDArray[Any]:
    """One agent's (time, generation) rows of the applied commands, in time order."""
    rows: NDArray[Any] = commands[commands[:, 1] == agent][:, [0, generation]]
    ordered: NDArray[Any] = rows[np.argsort(rows[:, 0], kind="stable")]
    return ordered


def command_gaps(
    commands: NDArray[Any],
    generation: int,
    agents: Sequence[int],
    around: float,
    sampling_time: float,
) -> dict[str, dict[str, float | int]]:
    """Split the command gaps of ``agents`` near sim time ``around`` by where they came from.

    ``generation`` is the column of the assignment generation in ``commands`` (the flight
    record's ``command_columns``). A *hand-over* gap lies between the last command of one
    generation and the first of the next: the proxy switching the agent from the old
    controller to the new one. An *in-generation* gap lies between two commands of one
    controller: its ticks, or the path from it to the robot, paused. Each kind reports its
    longest gap [s] and the control periods it skipped (as `missed_cycles` counts them).
    """
    before, after = MIGRATION_WINDOW_S
    kinds: dict[str, dict[str, float | int]] = {
        "handover": {"largest_s": 0.0, "missed": 0},
        "in_generation": {"largest_s": 0.0, "missed": 0},
    }
    for agent in agents:
        rows = _agent_commands(commands, agent, generation)
        rows = rows[(rows[:, 0] >= around - before) & (rows[:, 0] <= around + after)]
        for (t0, g0), (t1, g1) in itertools.pairwise(rows.tolist()):
            kind = kinds["handover" if g1 != g0 else "in_generation"]
            gap = t1 - t0
            kind["largest_s"] = round(max(float(kind["largest_s"]), gap), 3)
            if gap > 1.5 * sampling_time:
                kind["missed"] = int(kind["missed"]) + round(gap / sampling_time) - 1
    return kinds


def failsafe_causes(
    arrays: dict[str, NDArray[Any]],
    migrations: Sequence[float],
    landing_from: float,
) -> dict[str, dict[str, int]]:
    """Count the failsafe entries by when they happened and which command gap led to them.

    When: within `MIGRATION_WINDOW_S` of a migration (sim times ``migrations``), from
    ``landing_from`` (sim time) on, or elsewhere. Which gap: the agent's last command before
    the event and its next one after came from different generations (``handover``), from
    the same one (``in_generation``), or no command followed (``no_command_after``).
    """
    columns = [str(c) for c in arrays["command_columns"]]
    generation = columns.index("generation")
    before, after = MIGRATION_WINDOW_S
    counts: dict[str, dict[str, int]] = {}
    for event in failsafe_events(arrays):
        at, agent = event["time"], event["agent"]
        if any(m - before <= at <= m + after for m in migrations):
            when = "migration"
        elif at >= landing_from:
            when = "landing"
        else:
            when = "elsewhere"
        rows = _agent_commands(arrays["commands"], agent, generation)
        earlier, later = rows[rows[:, 0] < at], rows[rows[:, 0] >= at]
        if not len(later):
            gap = "no_command_after"
        elif len(earlier) and earlier[-1, 1] != later[0, 1]:
            gap = "handover"
        else:
            gap = "in_generation"
        row = counts.setdefault(when, {})
        row[gap] = row.get(gap, 0) + 1
    return counts


def ignored_commands(arrays: dict[str, NDArray[Any]]) -> dict[str, int]:
    """Commands that reached the robots but were not flown, per reason, over all agents.

    ``stale_answer``: the command answered odometry older than ``maxCommandAge`` when it
    arrived (a round trip through the cloud too slow); such commands are not in the flight
    record's command table, so their gaps count as missed cycles.
    """
    if "ignored_reasons" not in arrays:
        return {}
    totals = np.asarray(arrays["ignored_commands"]).sum(axis=0)
    return {str(r): int(n) for r, n in zip(arrays["ignored_reasons"], totals, strict=True)}

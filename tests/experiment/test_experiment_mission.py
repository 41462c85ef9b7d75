"""The experiment's mission: phases, crossings that start and end at home, the landing."""

from __future__ import annotations

import itertools
from typing import Any

import pytest

from fleet_app.experiment.mission import ExperimentMission, MissionError


def test_each_phase_starts_and_ends_at_home_and_crosses_in_between() -> None:
    mission = ExperimentMission(schedule=(4, 7, 10), phase_seconds=30.0)
    home = mission.formation.hover_points(range(1, 11))
    for start in (0.0, 30.0, 60.0):
        for offset in (0.1, 5.9, 24.1, 29.9):
            targets = mission.targets(start + offset)
            assert all(targets[a] == home[a] for a in targets), (start, offset)
    assert mission.targets(7.0)[1] == home[2] and mission.targets(7.0)[2] == home[1]
    crossed = mission.targets(79.0)
    assert crossed[6] == home[7] and crossed[8] == home[9] and crossed[1] == home[1]


def test_the_fleet_grows_at_the_migration_times_then_lands() -> None:
    mission = ExperimentMission(schedule=(2, 4), phase_seconds=10.0, land_seconds=5.0)
    assert mission.migration_times() == [10.0]
    assert sorted(mission.targets(3.0)) == [1, 2] and sorted(mission.targets(11.0)) == [1, 2, 3, 4]
    assert mission.duration == 25.0
    assert all(z == 0.0 for _, _, z in mission.targets(21.0).values())


def test_pairs_of_two_controllers_never_cross() -> None:
    mission = ExperimentMission(schedule=(4,), phase_seconds=30.0)
    targets = mission.targets(7.0, together=lambda a, b: {a, b} != {1, 2})
    home = mission.formation.hover_points(range(1, 5))
    assert targets[1] == home[1] and targets[3] == home[4]


@pytest.mark.parametrize(
    ("mission", "word"),
    [
        (ExperimentMission(schedule=()), "--schedule"),
        (ExperimentMission(phase_seconds=5), "--phase-seconds"),
        (ExperimentMission(land_seconds=-1), "--land-seconds"),
    ],
)
def test_bad_settings_are_refused_by_flag(mission: ExperimentMission, word: str) -> None:
    with pytest.raises(MissionError, match=word):
        mission.validate()


def test_a_phase_whose_controllers_came_too_late_or_never_was_not_flown() -> None:
    from fleet_app.experiment.checks import checks
    from fleet_app.experiment.record import ExperimentRecord, Phase

    record = ExperimentRecord(phases=[Phase(0, 10, 2), Phase(10, 20, 4), Phase(20, 30, 6)])

    def flown(changes: list[tuple[int, float]]) -> bool:
        return checks(record, (2, 4, 6), changes, 1.0, 0.8, [], [])["every_phase_flown"]

    assert flown([(2, 0.0), (4, 12.0), (6, 25.0)])
    assert not flown([(2, 0.0), (4, 21.0), (6, 25.0)]), "4 agents only after their phase"
    assert not flown([(2, 0.0), (6, 25.0)]), "the 4-agent phase skipped"


def test_the_gaps_around_a_fault_are_measured_from_the_applied_commands() -> None:
    """A killed controller instance: the longest silence and the missed periods near it."""
    import numpy as np

    from fleet_app.experiment.checks import largest_gap, missed_cycles

    times = [0.0, 0.1, 0.2, 0.3, 0.47, 0.57, 0.67]  # the driver dies after 0.3 s
    commands = np.array([[t, agent] for t in times for agent in (1, 2)] + [[0.4, 3.0]])
    assert largest_gap(commands, [1, 2], 0.35) == pytest.approx(0.17)
    assert missed_cycles(commands, [1, 2], 0.35, 0.1) == 2
    assert largest_gap(commands, [3], 0.35) == 0.0


def _flight_record(
    rows: list[tuple[float, int, int]], holds: tuple[tuple[float, int], ...] = ()
) -> dict[str, Any]:
    """A flight record: the command table (time, agent, generation), a hold 0.5 s into each
    gap over 0.5 s, and the extra ``holds`` (time, agent)."""
    import numpy as np

    commands = np.array([[t, agent, 0.0, generation] for t, agent, generation in rows])
    events = list(holds)
    for agent in {a for _, a, _ in rows}:
        times = sorted(t for t, a, _ in rows if a == agent)
        events += [(t0 + 0.5, agent) for t0, t1 in itertools.pairwise(times) if t1 - t0 > 0.5]
    return {
        "commands": commands,
        "command_columns": np.array(["time", "agent", "roll", "generation"]),
        "event_time": np.array([t for t, _ in events]),
        "event_agent": np.array([a for _, a in events]),
        "event_kind": np.array(["mode"] * len(events)),
        "event_detail": np.array(["nominal->hold"] * len(events)),
    }


def test_command_gaps_tell_the_hand_over_from_a_paused_controller() -> None:
    """At a migration (t = 1.0) agent 1 switches generations after a 0.3 s gap; agent 2 keeps
    its controller, which pauses for 0.6 s: two kinds, each with its own missed periods."""
    from fleet_app.experiment.checks import command_gaps, failsafe_causes

    agent1 = [(0.1 * k, 1, 1) for k in range(8)] + [(1.0 + 0.1 * k, 1, 2) for k in range(20)]
    agent2 = [(0.1 * k, 2, 1) for k in range(12)] + [(1.7 + 0.1 * k, 2, 1) for k in range(10)]
    arrays = _flight_record(agent1 + agent2)
    gaps = command_gaps(arrays["commands"], 3, [1, 2], 1.0, 0.1)
    assert gaps["handover"]["largest_s"] == pytest.approx(0.3)
    assert gaps["handover"]["missed"] == 2
    assert gaps["in_generation"]["largest_s"] == pytest.approx(0.6)
    assert gaps["in_generation"]["missed"] == 5
    assert failsafe_causes(arrays, [1.0], 20.0) == {"migration": {"in_generation": 1}}


def test_failsafe_causes_say_when_and_after_which_gap() -> None:
    from fleet_app.experiment.checks import failsafe_causes

    handover = [(0.0, 1, 1), (0.1, 1, 1), (0.8, 1, 2), (0.9, 1, 2)]  # hold at 0.6
    elsewhere = [(10.0, 2, 3), (10.7, 2, 3)]  # hold at 10.5
    landing = [(20.0, 3, 3), (20.6, 3, 3)]  # hold at 20.5, the landing began at 20
    last = [(10.0, 4, 3)]  # and a hold at 11.0 that no command ended
    arrays = _flight_record(handover + elsewhere + landing + last, holds=((11.0, 4),))
    assert failsafe_causes(arrays, [0.5], 20.0) == {
        "migration": {"handover": 1},
        "elsewhere": {"in_generation": 1, "no_command_after": 1},
        "landing": {"in_generation": 1},
    }

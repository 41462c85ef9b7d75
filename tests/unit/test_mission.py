"""The mission planner's core: phases, targets from odometry, refusals, the status' assignment."""

from __future__ import annotations

import json

import pytest

from cnmpc_fleet.ros.fleet_msgs import Assignment, ControllerAssignment
from mission_planner.assignment import assignment_from_status, migrating, owners
from mission_planner.formation import Crossing
from mission_planner.mission import AGENTS_MAX, Mission, Phase, Refused


def flying(altitude: float = 1.5) -> Mission:
    mission = Mission(altitude=altitude)
    mission.observe(1, (0.0, 0.0, 0.02))
    mission.observe(2, (1.5, 0.0, 0.02))
    assert mission.command("takeoff") is None
    return mission


def test_grounded_means_no_references() -> None:
    mission = Mission()
    mission.observe(1, (0.0, 0.0, 0.0))
    assert mission.phase is Phase.GROUNDED and mission.targets([1]) == {}


def test_takeoff_anchors_each_agent_where_it_stands() -> None:
    mission = flying()
    mission.observe(1, (0.3, -0.2, 0.9))  # drifting on the way up changes nothing
    assert mission.targets([1, 2]) == {1: (0.0, 0.0, 1.5), 2: (1.5, 0.0, 1.5)}


def test_an_agent_joining_in_flight_is_anchored_where_it_first_reports() -> None:
    mission = flying()
    assert 3 not in mission.targets([1, 2, 3]), "no odometry yet: no target"
    mission.observe(3, (3.0, 0.0, 0.0))
    assert mission.targets([1, 2, 3])[3] == (3.0, 0.0, 1.5)
    mission.forget(3)
    assert 3 not in mission.targets([1, 2, 3])


def test_land_descends_under_the_anchors_then_grounds_once_all_are_down() -> None:
    mission = flying()
    mission.targets([1, 2])
    mission.observe(1, (0.0, 0.0, 1.5))
    mission.observe(2, (1.5, 0.0, 1.5))
    assert mission.command("land") is None
    assert mission.targets([1, 2]) == {1: (0.0, 0.0, 0.0), 2: (1.5, 0.0, 0.0)}
    mission.observe(1, (0.0, 0.0, 0.05))
    mission.observe(2, (1.5, 0.0, 0.6))
    assert mission.phase is Phase.LANDING and mission.targets([1, 2])
    mission.observe(2, (1.5, 0.0, 0.04))
    assert mission.targets([1, 2]) == {} and mission.phase is Phase.GROUNDED


def test_land_while_grounded_and_takeoff_while_airborne_change_nothing() -> None:
    mission = Mission()
    assert mission.command("land") is None and mission.phase is Phase.GROUNDED
    mission = flying()
    anchors = dict(mission.anchors)
    mission.observe(1, (9.0, 9.0, 1.5))
    assert mission.command(" TakeOff ") is None and mission.anchors == anchors


@pytest.mark.parametrize("text", ["", "jump", "takeoff now"])
def test_unknown_commands_are_refused_saying_what_is_allowed(text: str) -> None:
    outcome = Mission().command(text)
    assert isinstance(outcome, Refused) and "takeoff, land" in outcome.reason


def test_desired_agents_within_the_fleet_spec_bounds_only() -> None:
    mission = Mission()
    assert mission.desire(7) is None and mission.desired_agents == 7
    outcome = mission.desire(AGENTS_MAX + 1)
    assert isinstance(outcome, Refused) and str(AGENTS_MAX) in outcome.reason
    assert mission.desired_agents == 7, "a refused count loses nothing"


def test_the_assignment_is_the_operators_status() -> None:
    status = {
        "assignmentGeneration": 3,
        "controllers": [
            {"name": "cnmpc-1", "agents": [1, 2, 3, 4, 5], "generation": 3, "readyReplicas": 1},
            {"name": "cnmpc-2", "agents": [6, 7, 8, 9, 10], "generation": 3},
        ],
    }
    assert assignment_from_status("demo", status) == Assignment(
        generation=3,
        fleet="demo",
        controllers=[
            ControllerAssignment("cnmpc-1", [1, 2, 3, 4, 5], 3),
            ControllerAssignment("cnmpc-2", [6, 7, 8, 9, 10], 3),
        ],
    )
    assert assignment_from_status("demo", None) is None
    assert assignment_from_status("demo", {"observedGeneration": 1}) is None


def test_a_snapshot_brings_the_phase_and_anchors_back() -> None:
    mission = flying()
    again = Mission(altitude=1.5)
    assert again.restore(mission.snapshot()) is None
    assert again.phase is Phase.AIRBORNE and again.anchors == mission.anchors
    assert again.targets([1, 2]) == mission.targets([1, 2])


@pytest.mark.parametrize(
    "data",
    [
        None,
        {},
        {"phase": "hovering", "anchors": {}},
        {"phase": "airborne", "anchors": {"x": [0, 0]}},
        {"phase": "airborne", "anchors": {"1": [0.0]}},
    ],
)
def test_a_bad_snapshot_is_refused_and_changes_nothing(data: object) -> None:
    mission = flying()
    before = mission.snapshot()
    assert isinstance(mission.restore(data), Refused)
    assert mission.snapshot() == before


def crossing_mission(agents: int, step: float = 6.0) -> Mission:
    mission = Mission(altitude=1.0, crossing=Crossing(step_seconds=step))
    for agent in range(1, agents + 1):
        row, column = divmod(agent - 1, 5)
        mission.observe(agent, (1.5 * column, 1.5 * row, 0.0))
    mission.command("takeoff")
    return mission


def test_crossing_sends_row_neighbours_across_each_other_rows_taking_turns() -> None:
    mission = crossing_mission(10)
    home = mission.targets(range(1, 11), now=100.0)
    assert mission.targets(range(1, 11), now=105.9) == home
    even_rows = mission.targets(range(1, 11), now=107.0)
    assert (even_rows[1], even_rows[2]) == (home[2], home[1])
    assert (even_rows[3], even_rows[4]) == (home[4], home[3])
    assert all(even_rows[a] == home[a] for a in (5, 6, 7, 8, 9, 10))
    assert mission.targets(range(1, 11), now=113.0) == home
    odd_rows = mission.targets(range(1, 11), now=119.0)
    assert (odd_rows[6], odd_rows[7], odd_rows[8]) == (home[7], home[6], home[9])
    assert all(odd_rows[a] == home[a] for a in (1, 2, 3, 4, 5, 10))


def test_crossing_never_sends_two_controllers_agents_across_each_other() -> None:
    mission = crossing_mission(7)
    home = mission.targets(range(1, 8), now=0.0)
    split = {1: "a", 2: "b", 3: "a", 4: "a"}
    moved = mission.targets(range(1, 8), now=7.0, together=lambda x, y: split[x] == split[y])
    assert (moved[1], moved[2]) == (home[1], home[2])
    assert (moved[3], moved[4]) == (home[4], home[3])


def test_crossing_every_agent_of_a_full_cycle_moves_and_the_clock_survives_a_restart() -> None:
    mission = crossing_mission(10)
    home = mission.targets(range(1, 11), now=0.0)
    moved = set()
    for t in range(0, 24):
        targets = mission.targets(range(1, 11), now=float(t))
        moved |= {a for a in targets if targets[a] != home[a]}
    assert moved == {1, 2, 3, 4, 6, 7, 8, 9}
    again = Mission(crossing=Crossing())
    assert again.restore(json.loads(json.dumps(mission.snapshot()))) is None
    assert again.targets(range(1, 11), now=7.0) == mission.targets(range(1, 11), now=7.0)


def test_owners_leave_out_an_agent_listed_twice() -> None:
    assignment = Assignment(
        generation=3,
        fleet="demo",
        controllers=[
            ControllerAssignment(name="cnmpc-1", agents=[1, 2, 3], generation=1),
            ControllerAssignment(name="cnmpc-2", agents=[3, 4], generation=3),
        ],
    )
    assert owners(assignment) == {1: "cnmpc-1", 2: "cnmpc-1", 4: "cnmpc-2"}
    assert owners(None) == {}


def test_an_agent_that_joins_in_flight_climbs_before_it_crosses() -> None:
    mission = crossing_mission(7)
    home = mission.targets(range(1, 8), now=0.0)
    mission.observe(8, (3.0, 1.5, 0.01))
    mission.observe(9, (4.5, 1.5, 0.01))
    joined = mission.targets(range(1, 10), now=17.0)  # step 2: everyone home
    assert joined[8] == (3.0, 1.5, 1.0) and joined[9] == (4.5, 1.5, 1.0)
    odd_rows = mission.targets(range(1, 10), now=19.0)  # step 3: the odd rows' pairs
    assert (odd_rows[6], odd_rows[7]) == (home[7], home[6]), "the old agents cross"
    assert (odd_rows[8], odd_rows[9]) == (joined[8], joined[9]), "the new ones climb first"
    again = Mission(crossing=Crossing())
    assert again.restore(json.loads(json.dumps(mission.snapshot()))) is None
    assert again.targets(range(1, 10), now=19.0) == odd_rows, "a restart keeps the join time"
    later = mission.targets(range(1, 10), now=43.0)  # step 7: the odd rows' pairs again
    assert (later[8], later[9]) == (joined[9], joined[8]), "then they cross like the others"


def test_no_target_moves_during_a_migration_until_a_step_begins_after_it() -> None:
    mission = crossing_mission(10)
    home = mission.targets(range(1, 11), now=0.0)
    swapped = mission.targets(range(1, 11), now=7.0)  # step 1: the even rows' pairs
    assert swapped != home
    mission.hold(8.0, migrating=True)  # the fleet starts migrating during step 1
    assert mission.targets(range(1, 11), now=9.0) == swapped, "the swap under way finishes"
    assert mission.targets(range(1, 11), now=13.0) == swapped, "step 2 would send it home"
    mission.observe(11, (0.0, 3.0, 0.01))  # joins while the fleet migrates
    during = mission.targets(range(1, 12), now=19.0)  # step 3 would swap the odd rows
    assert {a: during[a] for a in range(1, 11)} == swapped
    assert during[11] == (0.0, 3.0, 1.0), "a joining agent climbs above its start"
    mission.hold(19.5, migrating=True)  # still migrating: the hold's start stays
    mission.hold(20.0, migrating=False)
    assert mission.targets(range(1, 12), now=21.0) == during, "step 3 began during it"
    after = mission.targets(range(1, 12), now=25.0)  # step 4, begun after it: home
    assert {a: after[a] for a in range(1, 11)} == home
    later = mission.targets(range(1, 12), now=31.0)  # step 5: the even rows' pairs again
    assert {a: later[a] for a in range(1, 11)} == swapped
    mission.hold(32.0, migrating=True)  # a second migration freezes step 5's swaps
    assert mission.targets(range(1, 12), now=37.0) == later


def test_a_fleet_migrates_until_the_operator_runs_every_controllers_assignment() -> None:
    def fleet(agents: int, status_agents: int, progressing: str) -> dict[str, object]:
        status = {
            "agents": status_agents,
            "conditions": [
                {"type": "Ready", "status": "False"},  # e.g. a problem: not a migration
                {"type": "Progressing", "status": progressing},
            ],
        }
        return {"spec": {"agents": agents}, "status": status}

    assert not migrating(fleet(7, 7, "False"))
    assert migrating(fleet(10, 7, "False")), "the operator has not taken the new count yet"
    assert migrating(fleet(10, 10, "True")), "a controller does not run its assignment yet"
    assert not migrating({"spec": {"agents": 4}, "status": {}}), "no operator status yet"


def test_a_held_swap_is_undone_only_in_a_home_step_never_as_the_next_row_swaps() -> None:
    """The full run's 0.40 m: a swap held through a migration was undone at the step where
    the neighbouring row's pairs began to swap, so both rows moved at once."""
    mission = crossing_mission(10)
    home = mission.targets(range(1, 11), now=0.0)
    odd_rows = mission.targets(range(1, 11), now=19.0)  # step 3: the odd rows' pairs
    mission.hold(20.0, migrating=True)
    mission.hold(26.0, migrating=False)  # over during step 4 (home, but begun during it)
    assert mission.targets(range(1, 11), now=27.0) == odd_rows
    step_5 = mission.targets(range(1, 11), now=31.0)  # the even rows' step: not a home one
    assert step_5 == odd_rows, "neighbouring rows never move at once"
    assert mission.targets(range(1, 11), now=37.0) == home, "step 6: home"
    again = mission.targets(range(1, 11), now=43.0)  # step 7: the odd rows' pairs again
    assert again == odd_rows

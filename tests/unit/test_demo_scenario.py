"""The demo's mission and the planner's formation: pure functions of time and agent ids."""

from __future__ import annotations

import numpy as np
import pytest

from cnmpc_node.ros_messages import reference_from_trajectory
from fleet_app.demo.scenario import Scenario, ScenarioError
from fleet_app.demo.summary import checks
from mission_planner.formation import Formation, swapped
from mission_planner.references import reference_message
from sim.swarm import Grid


def test_hover_points_are_straight_above_the_simulators_start_grid() -> None:
    formation, grid = Formation(altitude=1.2), Grid()
    for agent_id in range(1, 23):
        x, y, z = formation.hover_point(agent_id)
        assert (x, y) == grid.position(agent_id) and z == 1.2


def test_phases_grow_the_fleet_and_the_planners_mission_crosses_in_each_second_half() -> None:
    """The planner's mission (taken off at once, anchored where the agents stand): home in
    the first half of each phase, a crossing turn in the second (even rows, then odd)."""
    scenario = Scenario(schedule=(4, 7, 10), phase_seconds=20.0)
    assert scenario.duration == 60.0
    assert [scenario.phase(t) for t in (-3.0, 0.0, 19.9, 20.0, 59.9, 75.0)] == [0, 0, 0, 1, 2, 2]
    assert scenario.agents(1) == tuple(range(1, 8))
    mission, grid = scenario.mission(), Grid()
    assert mission.phase.value == "airborne"
    for agent_id in range(1, 11):
        mission.observe(agent_id, (*grid.position(agent_id), 0.0))
    hover = Formation().hover_points(range(1, 11))
    assert mission.targets(range(1, 5), 0.0) == {a: hover[a] for a in range(1, 5)}
    assert mission.targets(range(1, 5), 15.0) == swapped(
        swapped({a: hover[a] for a in range(1, 5)}, 1, 2), 3, 4
    )
    seven = mission.targets(range(1, 8), 25.0)
    assert seven == {a: hover[a] for a in range(1, 8)}, "home while the fleet changes"
    assert mission.targets(range(1, 8), 35.0) == swapped(seven, 6, 7), "then the odd row"
    assert mission.targets(range(1, 8), 35.0, lambda a, b: False) == seven, (
        "agents of two controllers never cross"
    )


def test_a_swap_needs_both_agents() -> None:
    points = Formation().hover_points([1, 3])
    assert swapped(points, 1, 2) == points


@pytest.mark.parametrize(
    ("scenario", "flag"),
    [
        (Scenario(schedule=()), "--schedule"),
        (Scenario(schedule=(4, 0)), "--schedule"),
        (Scenario(schedule=(101,)), "--schedule"),
        (Scenario(phase_seconds=1.0), "--phase-seconds"),
    ],
)
def test_bad_scenarios_are_refused_naming_the_flag(scenario: Scenario, flag: str) -> None:
    with pytest.raises(ScenarioError, match=flag):
        scenario.validate()


def test_the_cnmpc_reads_the_planners_reference_as_the_target_at_rest() -> None:
    msg = reference_message(7, (1.5, -3.0, 1.0), 1_700_000_000_000_000_000)
    assert msg.joint_names == ["uav7"] and msg.header.frame_id == "world"
    state = reference_from_trajectory(msg)
    assert state is not None
    np.testing.assert_array_equal(state[:6], [1.5, -3.0, 1.0, 0.0, 0.0, 0.0])


def test_the_demo_checks_fail_on_what_a_bad_run_shows() -> None:
    good = {
        "phases": [{"worst_error_m": 0.01}, {"worst_error_m": 0.02}],
        "handovers": [{}, {}],
        "min_pairwise_distance": 0.9,
        "r_safe": 0.8,
        "failsafe_events": [],
    }
    assert all(checks(good, 2).values())
    assert not checks({**good, "min_pairwise_distance": 0.79}, 2)["separation_kept"]
    assert not checks({**good, "failsafe_events": [{"change": "nominal->hold"}]}, 2)["no_failsafe"]
    assert not checks({**good, "phases": [{"worst_error_m": 0.5}]}, 2)["every_phase_flown"]
    slow = {**good, "phases": [{"worst_error_m": 0.01}, {"worst_error_m": 0.5}]}
    assert not checks(slow, 2)["every_agent_arrived"]

"""Closed loop with the model as plant at 100 Hz: swaps finish and nobody comes too close.

What a user would notice: every agent reaches its goal, and the distance between any two,
checked at every plant step and not only at the controller's samples, never drops below
``r_safe``. The between-sample margin is added on top of ``r_safe`` in the constraints, so
no tolerance is subtracted here.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from cnmpc_fleet.spec.model import NmpcSpec
from cnmpc_node.closed_loop import ClosedLoopResult, circle_swap, line_swap, simulate
from cnmpc_node.plan import BackendResult
from cnmpc_node.sqp import CorridorSqp

SPEC = dataclasses.replace(NmpcSpec(), time_budget=60.0)
"""Behaviour, not speed: a budget no machine misses, so a busy machine cannot turn solves into
fallbacks (the plant is simulated, so the loop waits for every solve)."""
REACH_TOLERANCE = 0.1
"""Every agent within this distance [m] of its goal."""


def _assert_safe_and_done(result: ClosedLoopResult, spec: NmpcSpec, within: float) -> None:
    assert result.min_separation >= spec.r_safe, result.min_separation
    assert result.reach_time is not None and result.reach_time <= within, result.reach_time
    assert result.final_error < REACH_TOLERANCE
    assert all(np.all(np.isfinite(p)) for p in result.positions)


@pytest.mark.slow
@pytest.mark.parametrize(("agents", "within"), [(2, 5.0), (4, 7.0), (7, 8.0)])
def test_agents_on_a_circle_swap_through_the_centre(agents: int, within: float) -> None:
    result = simulate(SPEC, circle_swap(agents), steps=100)
    _assert_safe_and_done(result, SPEC, within)
    assert result.fallbacks <= 2


@pytest.mark.slow
def test_an_exactly_symmetric_head_on_swap_is_resolved_by_the_tie_break() -> None:
    result = simulate(SPEC, circle_swap(2, jitter=0.0), steps=80)
    _assert_safe_and_done(result, SPEC, 5.0)


@pytest.mark.slow
def test_two_lines_of_seven_swap_sides() -> None:
    result = simulate(SPEC, line_swap(7), steps=100)
    _assert_safe_and_done(result, SPEC, 8.0)


@pytest.mark.slow
def test_a_round_trip_delay_is_compensated_by_the_predictor() -> None:
    result = simulate(SPEC, circle_swap(4), steps=100, delay=0.2)
    _assert_safe_and_done(result, SPEC, 8.0)


def _starved(k: int) -> float:
    """Every third solve 0.35 s late: a controller starved of CPU, as on the report's busy
    host (stepped: the lateness is given, not measured)."""
    return 0.35 if k % 3 == 2 else 0.0


def _f8_loop(late_safe: bool, stall: Callable[[int], float] | None) -> ClosedLoopResult:
    """F8's conditions (issue 13): 10 % loss of odometry and of commands, 100 ms each way,
    four agents crossing the centre."""
    return simulate(
        SPEC,
        circle_swap(4),
        steps=300,
        delay=0.2,
        loss=0.1,
        late_safe=late_safe,
        stall=stall,
        stop_after_arrival=1.0,
    )


@pytest.mark.slow
@pytest.mark.parametrize("stall", [None, _starved], ids=["on-time", "starved"])
def test_ten_percent_loss_and_100_ms_each_way_keep_r_safe(
    stall: Callable[[int], float] | None,
) -> None:
    """F8 on the shell `fleet cnmpc` runs (late-safe): rSafe kept, also when starved.

    The late-safe loop flies on the wall clock, so a starved machine arrives later (more
    ticks on the flown plan): safety is the check; arrival only has to happen at all."""
    _assert_safe_and_done(_f8_loop(True, stall), SPEC, 29.0)


def _late_at_every_solve(k: int) -> float:
    """Every solve 0.25 s late: a controller starved throughout."""
    return 0.25


@pytest.mark.slow
def test_f8_late_at_every_solve_only_the_earlier_shell_breaks_r_safe() -> None:
    """What makes F8 discriminating (issue 13): the shell `fleet cnmpc` had when the issue was
    filed solved inline at its tick, so a starved controller's commands acted as late as its
    solves were (the overrun ticks skipped), and under F8's loss and delay that broke rSafe,
    as on the report's busy host (0.706 m). The late-safe shell never flies an answer late:
    its agents fly the checked plan and brake, so they stay apart (they do not arrive while
    every answer is late; safe, not useful). Stepped (the lateness is given, the loss seeded;
    with the wall time of the solves left out of the earlier shell) and far from the bound on
    both sides, so a solver change does not flip it: 0.53 m against 2.05 m when written."""
    earlier = _f8_loop(False, _late_at_every_solve)
    assert earlier.min_separation < SPEC.r_safe, earlier.min_separation
    late_safe = _f8_loop(True, _late_at_every_solve)
    assert late_safe.min_separation >= SPEC.r_safe, late_safe.min_separation
    assert all(np.all(np.isfinite(p)) for p in late_safe.positions)


@pytest.mark.slow
@pytest.mark.parametrize("solver", ["ipopt", "ipopt-tuned"])
def test_the_ipopt_solvers_fly_the_same_swap_safely(solver: str) -> None:
    result = simulate(SPEC, line_swap(4), steps=60, solver=solver)
    _assert_safe_and_done(result, SPEC, 6.0)


@pytest.mark.slow
def test_an_impossible_deadline_keeps_the_plant_fed_with_finite_hover() -> None:
    rushed = dataclasses.replace(SPEC, time_budget=1e-6)
    result = simulate(rushed, line_swap(2), steps=20)
    assert result.fallbacks == 20 and result.deadline_misses == 20
    assert all(np.all(np.isfinite(p)) for p in result.positions)
    assert result.min_separation >= SPEC.r_safe
    start = line_swap(2).start
    assert np.allclose(result.positions[-1], start, atol=1e-6)


@pytest.mark.slow
def test_a_solver_outage_mid_swap_brings_the_agents_to_rest_on_their_last_plan(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Plans end at rest, so the shifted last plan is a safe way to stop when solves fail."""
    calls = {"count": 0}
    solve = CorridorSqp.solve

    def failing_from_step_15(self: CorridorSqp, *args: Any) -> BackendResult:
        calls["count"] += 1
        if calls["count"] > 16:  # the first call is the controller's warm-up
            return BackendResult(None, 0, "outage", False)
        return solve(self, *args)

    monkeypatch.setattr(CorridorSqp, "solve", failing_from_step_15)
    result = simulate(SPEC, circle_swap(7), steps=60)
    assert result.fallbacks == 60 - 15
    assert result.min_separation >= SPEC.r_safe
    last = np.stack(result.positions[-5:])
    # about at rest: under 0.2 m/s, what open-loop model mismatch leaves after 4.5 s
    assert np.max(np.abs(np.diff(last, axis=0))) < 0.02


@pytest.mark.slow
def test_stacked_agents_swap_heights_and_keep_rsafe_in_3d() -> None:
    """Columns of two agents one above the other swap heights: seen from above every
    column is one point, so only a 3D separation lets them pass (the 100 Hz check is 3D)."""
    from cnmpc_node.scenario_file import stacked_swap

    result = simulate(SPEC, stacked_swap(5), steps=80)
    _assert_safe_and_done(result, SPEC, 6.0)


@pytest.mark.slow
def test_goals_safe_in_3d_but_closer_than_rsafe_from_above_are_reached() -> None:
    from cnmpc_node.scenario_file import close_goals

    scenario = close_goals(4)
    horizontal = np.linalg.norm(scenario.goals[0, :2] - scenario.goals[2, :2])
    assert horizontal < SPEC.r_safe <= np.linalg.norm(scenario.goals[0] - scenario.goals[2])
    result = simulate(SPEC, scenario, steps=80)
    _assert_safe_and_done(result, SPEC, 6.0)


IPOPT_WARM_ARRIVAL = {
    "circle-swap-7": 2.5,
    "close-goals-7": 2.5,
    "dense-grid-7": 2.3,
    "layered-swap-7": 2.4,
    "line-swap-7": 2.4,
    "opposing-flows-7": 4.7,
    "random-planar-7": 2.3,
    "stacked-swap-7": 2.6,
    "dense-grid-10": 2.4,
}
"""Arrival [s] (every agent within 0.2 m) of ``ipopt-warm`` on the shipped 7-agent files and
on dense-grid-10 (the file on which splitting the pairs at the plan's middles arrived 1.33x
later), as `fleet bench solver --scenario` measured it (lockstep, N = 20; it does not depend
on the machine's speed when no solve hits its cap)."""


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(IPOPT_WARM_ARRIVAL))
def test_every_shipped_seven_agent_family_and_the_dense_grid_of_ten_arrive_in_time(
    name: str,
) -> None:
    """The goal of issue 12 on the shipped files: rSafe in 3D at every plant step, no
    stall, and arrival no later than 1.25x the exact solver's (with the plan handed over
    from a first solve as `fleet bench solver` does)."""
    from pathlib import Path

    from cnmpc_node.bench_solver import cold_start
    from cnmpc_node.scenario_file import load

    spec = dataclasses.replace(NmpcSpec(horizon=20), time_budget=60.0)
    shipped = Path(__file__).resolve().parents[2] / "cnmpc_node" / "scenarios"
    scenario = load(shipped / f"{name}.yaml", spec.r_safe).scenario
    _, plan = cold_start(spec, scenario, "sqp-corridor")
    limit = 1.25 * IPOPT_WARM_ARRIVAL[name]
    result = simulate(
        spec,
        scenario,
        steps=round(limit / spec.sampling_time) + 5,
        reach_tolerance=0.2,
        handover=plan,
        stop_after_arrival=0.5,
    )
    assert result.min_separation >= spec.r_safe, result.min_separation
    assert result.stalls == 0
    assert result.reach_time is not None and result.reach_time <= limit + 1e-9, result.reach_time


@pytest.mark.parametrize("solver", ["sqp-corridor", "ipopt-warm"])
def test_hand_overs_to_new_controllers_are_timed_and_leave_the_run_as_it_was(solver: str) -> None:
    """Each migration's new controller solves once on its own backend and is dropped: the
    run's own controller flies exactly as without them (a shared backend would hand it the
    new controller's trust regions or forget its multipliers)."""
    from cnmpc_node.bench_solver import cold_start

    scenario = circle_swap(3)
    _, plan = cold_start(SPEC, scenario, solver)
    alone = simulate(SPEC, scenario, 16, solver, handover=plan)
    measured = simulate(SPEC, scenario, 16, solver, handover=plan, migrations=(4, 8, 30))
    assert np.array_equal(np.array(alone.positions), np.array(measured.positions))
    assert alone.iterations == measured.iterations
    assert [step for step, _, _ in measured.migrations] == [0, 4, 8]
    assert measured.migrations[0][1:] == (measured.solve_times[0], measured.cpu_times[0])
    assert all(wall > 0.0 and cpu > 0.0 for _, wall, cpu in measured.migrations)
    assert len(measured.cpu_times) == len(measured.solve_times) == 16
    assert alone.migrations == []


def test_hand_overs_are_measured_in_lockstep_runs_only() -> None:
    with pytest.raises(ValueError, match="lockstep"):
        simulate(SPEC, circle_swap(2), 4, late_safe=True, migrations=(2,))


def test_the_second_iteration_re_solves_only_agents_whose_near_plan_moved() -> None:
    """`sqp.REFINE_STAGES`: whether an agent is solved again is decided by how far the first
    iteration moved the start of its plan (what flies before the next solve), not its tail.
    On a shipped 7-agent file that solves fewer QPs than deciding over the whole plan, and
    the run is as safe and arrives (lockstep, so the count does not depend on the machine)."""
    from pathlib import Path

    from cnmpc_node.bench_solver import cold_start
    from cnmpc_node.scenario_file import load
    from cnmpc_node.solver import backend_for
    from cnmpc_node.sqp import REFINE_STAGES

    spec = dataclasses.replace(NmpcSpec(horizon=20), time_budget=60.0)
    shipped = Path(__file__).resolve().parents[2] / "cnmpc_node" / "scenarios"
    scenario = load(shipped / "circle-swap-7.yaml", spec.r_safe).scenario
    backend = backend_for(spec, scenario.agents, "sqp-corridor")
    assert isinstance(backend, CorridorSqp) and spec.horizon > REFINE_STAGES
    solved = [0]
    agent_qp = backend._agent_qp

    def counting(*args: Any) -> Any:
        solved[0] += 1
        return agent_qp(*args)

    runs: dict[int, tuple[ClosedLoopResult, int]] = {}
    backend._agent_qp = counting  # type: ignore[method-assign]
    try:
        for stages in (spec.horizon, REFINE_STAGES):
            backend.refine_stages = stages
            backend.forget()
            _, plan = cold_start(spec, scenario, "sqp-corridor")
            solved[0] = 0
            result = simulate(
                spec, scenario, 60, reach_tolerance=0.2, handover=plan, stop_after_arrival=0.5
            )
            runs[stages] = (result, solved[0])
    finally:
        del backend._agent_qp
        backend.refine_stages = REFINE_STAGES
    for result, _ in runs.values():
        assert result.min_separation >= spec.r_safe, result.min_separation
        assert result.stalls == 0 and result.fallbacks == 0
        assert result.reach_time is not None
    whole, near = runs[spec.horizon], runs[REFINE_STAGES]
    assert near[1] < whole[1], (near[1], whole[1], near[0].reach_time, whole[0].reach_time)
    assert near[0].reach_time <= whole[0].reach_time + 0.3  # type: ignore[operator]


def test_a_step_at_the_halved_trust_bound_counts_as_reaching_the_re_solve_threshold() -> None:
    """`sqp.REFINE_ROUNDING`: an agent whose first step sits at a halved trust bound (0.5 x
    0.4 rad, exactly `REFINE_ABOVE`) is solved again whichever way ``(U + 0.2) - U`` rounds,
    so that the answer does not depend on the rounding of a DAQP build (FMA or not); a change
    clearly below the threshold, or made only after the first five stages, is not."""
    from cnmpc_node.sqp import REFINE_ABOVE, REFINE_STAGES, TRUST_REGION

    spec = NmpcSpec(horizon=20)
    backend = CorridorSqp(spec, 4)
    bound = 0.5 * float(TRUST_REGION[0])
    assert bound == REFINE_ABOVE
    before = np.zeros((spec.horizon, 4, 3))
    before[..., 0] = 0.15  # (0.15 + 0.2) - 0.15 rounds below 0.2
    after = before.copy()
    after[0, 0, 0] += bound
    after[1, 1, 1] += bound - 1e-3
    after[REFINE_STAGES, 2, 0] += 1.0
    after[2, 3, 2] += bound
    delta = np.abs(after - before)
    assert delta[0, 0, 0] < REFINE_ABOVE
    assert backend.refined(delta).tolist() == [True, False, False, True]

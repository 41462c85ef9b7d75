"""The transport-agnostic controller core: validation, counting, stale data, stats, handover."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from cnmpc_fleet.spec.model import NmpcSpec
from cnmpc_node.controller import CnmpcController
from cnmpc_node.model import NX, ModelParameters, hover_input
from cnmpc_node.sqp import CorridorSqp

SPEC = NmpcSpec(horizon=12, time_budget=60.0)
"""Behaviour, not speed: a budget no machine misses, so a solve is never a fallback here
(`fleet bench solver` measures how fast solves are)."""
HOVER = hover_input(ModelParameters.from_spec(SPEC))
IDS = (4, 9)


def _state(x: float, y: float = 0.0) -> np.ndarray:
    state = np.zeros(NX)
    state[:3] = [x, y, 1.0]
    return state


def _controller(spec: NmpcSpec = SPEC) -> CnmpcController:
    controller = CnmpcController(spec, IDS, "sqp-corridor")
    controller.update_odometry(4, _state(0.0), 0.0)
    controller.update_odometry(9, _state(3.0), 0.0)
    controller.update_reference(4, [0.0, 1.0, 1.0])
    controller.update_reference(9, [3.0, -1.0, 1.0])
    return controller


def test_bad_messages_are_rejected_and_counted_by_reason() -> None:
    controller = _controller()
    assert not controller.update_odometry(4, [math.nan] * NX, 0.1)
    assert not controller.update_odometry(4, np.zeros(3), 0.1)
    assert not controller.update_odometry(7, _state(0.0), 0.1)
    assert not controller.update_odometry(4, _state(0.0), math.inf)
    assert not controller.update_reference(9, [1.0, math.inf, 0.0])
    assert not controller.update_reference(12, [1.0, 0.0, 0.0])
    assert controller.stats.snapshot().rejected == {
        "non_finite": 3,
        "wrong_shape": 1,
        "unknown_agent": 2,
    }


def test_a_step_commands_every_agent_and_records_the_solve() -> None:
    controller = _controller()
    result = controller.step(0.05)
    assert set(result.commands) == set(IDS) and result.missing == ()
    assert result.solution is not None and result.solution.success
    for command in result.commands.values():
        assert command.shape == (3,) and np.all(np.isfinite(command))
    stats = result.stats
    assert stats.solves == 1 and stats.window == 1 and stats.fallbacks == 0
    assert math.isfinite(stats.median) and stats.median <= stats.p95 <= stats.max


def test_stale_odometry_holds_the_fallback_without_solving() -> None:
    controller = _controller()
    controller.step(0.1)
    controller.update_odometry(4, _state(0.0), 0.9)
    result = controller.step(1.0)  # agent 9 last reported at t = 0
    assert result.missing == (9,)
    assert result.solution is not None and result.solution.fallback
    assert "shifted" in result.solution.status
    assert result.stats.rejected.get("stale") == 1 and result.stats.fallbacks == 1


def test_an_older_message_does_not_replace_a_newer_one() -> None:
    controller = _controller()
    controller.update_odometry(4, _state(1.0), 0.2)
    controller.update_odometry(4, _state(5.0), 0.1)
    result = controller.step(0.2)
    assert result.solution is not None
    assert result.solution.plan[0, 0, 0] == pytest.approx(1.0)


def test_an_impossible_deadline_still_commands_finite_hover_then_the_shifted_plan() -> None:
    controller = _controller(dataclasses.replace(SPEC, time_budget=1e-6))
    for k in range(5):
        result = controller.step(0.1 * k)
        assert result.solution is not None and result.solution.fallback
        assert all(np.all(np.isfinite(c)) for c in result.commands.values())
    assert np.allclose(result.commands[4], HOVER)
    stats = controller.stats.snapshot()
    assert stats.deadline_misses == 5 and stats.fallbacks == 5


def test_a_handed_over_plan_is_the_first_warm_start() -> None:
    first = _controller()
    backend = first.solver.backend  # cached: the three controllers share it
    assert isinstance(backend, CorridorSqp)
    # Every agent re-solved in each solve's second iteration, so that re-solving from the
    # same state converges the plan (with `sqp.REFINE_ABOVE` each solve stays one small
    # step from converged, about 0.03 in the inputs, and the gap below measures that step).
    kept, backend.refine_above = backend.refine_above, 0.0
    try:
        for _ in range(10):
            plan = first.step(0.2).solution
        assert plan is not None
        cold, warm = _controller(), _controller()
        warm.handover(plan.as_plan(), 0.2)
        for controller in (cold, warm):
            controller.update_odometry(4, plan.plan[1, 0], 0.3)
            controller.update_odometry(9, plan.plan[1, 1], 0.3)
        cold_result, warm_result = cold.step(0.3), warm.step(0.3)
    finally:
        backend.refine_above = kept
    assert warm_result.solution is not None and warm_result.solution.success
    assert cold_result.solution is not None
    handed = plan.inputs[1]
    warm_gap = np.abs(warm_result.solution.command - handed).max()
    cold_gap = np.abs(cold_result.solution.command - handed).max()
    assert warm_gap < cold_gap / 3


def test_the_delay_moves_the_start_state_along_the_commands_in_flight() -> None:
    controller = _controller()
    controller.delay = 0.2
    controller.update_odometry(4, np.r_[0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0], 0.0)
    result = controller.step(0.1)
    assert result.solution is not None
    # measured at t = 0 moving at 1 m/s; the command acts at 0.1 + 0.1: about 0.2 m on.
    assert result.solution.plan[0, 0, 0] == pytest.approx(0.2, abs=0.02)


def test_an_agent_without_a_reference_holds_its_position() -> None:
    controller = CnmpcController(SPEC, IDS, "sqp-corridor")
    controller.update_odometry(4, _state(0.0), 0.0)
    controller.update_odometry(9, _state(3.0, 2.0), 0.0)
    controller.update_reference(4, [0.0, 1.0, 1.0])
    result = controller.step(0.0)
    assert result.solution is not None
    assert np.allclose(result.solution.plan[-1, 1, :3], [3.0, 2.0, 1.0], atol=0.05)


def test_agents_that_never_get_closer_make_the_controller_report_a_stall() -> None:
    """The plant ignores the commands (a jam, seen from the controller): after the window
    the step says stalled, while every solve may well have 'converged'."""
    controller = _controller()
    for k in range(70):
        now = 0.1 * k
        controller.update_odometry(4, _state(0.0), now)
        controller.update_odometry(9, _state(3.0), now)
        result = controller.step(now)
    assert result.progress is not None and result.progress.stalled
    assert result.progress.no_progress_seconds >= 5.0
    assert controller.progress.snapshot().stalls == 1


def _late_safe() -> CnmpcController:
    controller = CnmpcController(SPEC, IDS, "sqp-corridor", late_safe=True)
    controller.update_odometry(4, _state(0.0), 0.0)
    controller.update_odometry(9, _state(3.0), 0.0)
    controller.update_reference(4, [0.0, 1.0, 1.0])
    controller.update_reference(9, [3.0, -1.0, 1.0])
    return controller


def test_late_safe_sends_nothing_before_its_first_answer_and_that_answer_at_its_tick() -> None:
    controller = _late_safe()
    first = controller.publish_tick(0.0, None, False)
    assert first.commands == {} and not first.late
    request = controller.request(0.0)
    assert request is not None and request.tick == pytest.approx(SPEC.sampling_time)
    answer = controller.solve(request)
    assert answer.solution.success
    sent = controller.publish_tick(request.tick, answer, False)
    assert sent.solution is answer.solution and not sent.late
    flown = controller.flown
    assert flown is not None and flown.plan.horizon == 2 * SPEC.horizon, "plan and its tail"
    assert np.abs(flown.plan.states[-1, :, 3:6]).max() < 0.05, "the tail ends at rest"
    for i, agent in enumerate(IDS):
        assert np.array_equal(sent.commands[agent], answer.solution.inputs[0, i])
    with pytest.raises(RuntimeError):
        controller.step(0.2)


def test_late_safe_continues_the_flown_plan_while_no_answer_is_ready() -> None:
    """Tick after tick without an answer the flown plan's next inputs go out, then at the
    end of plan and tail hover; an answer made for an earlier tick is counted, not sent."""
    controller = _late_safe()
    controller.publish_tick(0.0, None, False)
    request = controller.request(0.0)
    assert request is not None
    answer = controller.solve(request)
    dt = SPEC.sampling_time
    controller.publish_tick(dt, answer, False)
    flown = controller.flown
    assert flown is not None
    stale = controller.request(dt)
    assert stale is not None
    stale_answer = controller.solve(stale)
    for stage in range(1, 2 * SPEC.horizon + 3):
        result = controller.publish_tick(dt * (1 + stage), None, True)
        assert result.late and result.solution is None
        expected = flown.plan.inputs[stage] if stage < flown.plan.horizon else HOVER
        for i, agent in enumerate(IDS):
            assert np.allclose(
                result.commands[agent], expected[i] if expected.ndim == 2 else expected
            )
    misses = controller.stats.snapshot().deadline_misses
    late = controller.publish_tick(dt * 40, stale_answer, False)
    assert late.late and late.solution is None
    assert controller.stats.snapshot().deadline_misses == misses + 1
    assert controller.late_ticks == 2 * SPEC.horizon + 3
    assert controller.flown is flown and controller.brakes == 0, "a safe plan is kept"


def test_late_safe_brakes_when_the_measured_state_leaves_the_flown_plan_unsafe() -> None:
    """A plant that is not the model: the agents are measured heading at each other, which
    the flown plan (made for agents at rest) does not know; the next tick without an answer
    replaces it by a braking plan from the measured state."""
    controller = _late_safe()
    controller.publish_tick(0.0, None, False)
    request = controller.request(0.0)
    assert request is not None
    dt = SPEC.sampling_time
    controller.publish_tick(dt, controller.solve(request), False)
    rushing = [_state(0.0), _state(2.2)]
    rushing[0][3], rushing[1][3] = 1.5, -1.5
    controller.update_odometry(4, rushing[0], dt)
    controller.update_odometry(9, rushing[1], dt)
    result = controller.publish_tick(2 * dt, None, True)
    assert result.late and controller.brakes == 1
    for i, agent in enumerate(IDS):
        assert result.commands[agent][1] * rushing[i][3] < 0, "pitch against the velocity"


def _lazy_pieces(controller: CnmpcController) -> dict[str, set[object]]:
    """What the control thread's model builds on first use, by kind."""
    model = controller._model
    return {
        "rollouts": set(model._rollouts),
        "steps": set(model._mapped),
        "variable steps": set(model._mapped_variable),
    }


def test_the_control_thread_builds_nothing_at_its_first_ticks() -> None:
    """The controller's warm-up builds every piece its tick path evaluates lazily (after a
    migration, those first ticks delayed their commands), so ticks with one stamp per agent
    and with a shared one, with and without a new answer, find them all built."""
    controller = _late_safe()
    built = _lazy_pieces(controller)
    assert (SPEC.horizon, len(IDS)) in built["rollouts"]
    now = 0.0
    controller.publish_tick(now, None, False)
    for tick in range(6):
        request = controller.request(now)
        assert request is not None
        answer = controller.solve(request) if tick % 3 != 2 else None  # every third late
        now = request.tick
        for i, agent in enumerate(IDS):
            stamp = now - 0.02 * (i + 1) if tick % 2 else now - 0.02
            controller.update_odometry(agent, _state(3.0 * i), stamp)
        controller.publish_tick(now, answer, False)
    assert controller.flown is not None
    assert _lazy_pieces(controller) == built

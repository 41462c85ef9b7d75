"""The solver facade: names, caching, warm starts, the deadline and the safe fallback."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from cnmpc_fleet.spec.fields import field_info
from cnmpc_fleet.spec.model import NmpcSpec
from cnmpc_node.model import NX, ModelParameters, hover_input
from cnmpc_node.plan import Plan, shifted_plan
from cnmpc_node.solver import DEFAULT_SOLVER, SOLVER_NAMES, NmpcSolver, backend_for

SPEC = NmpcSpec(horizon=12, time_budget=60.0)
"""Behaviour, not speed: a budget no machine misses (the cold first solve included)."""
HOVER = hover_input(ModelParameters.from_spec(SPEC))


def _two_agents() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    x = np.zeros((2, NX))
    x[:, :3] = [[0.0, 0.0, 1.0], [3.0, 0.0, 1.0]]
    refs = x.copy()
    refs[:, 1] += 1.0
    return x, refs, np.tile(HOVER, (2, 1))


def test_the_spec_offers_exactly_the_solvers_that_exist_and_defaults_to_the_fast_one() -> None:
    solver_field = next(f for f in dataclasses.fields(NmpcSpec) if f.name == "solver")
    assert field_info(solver_field).enum == SOLVER_NAMES
    assert NmpcSpec().solver == DEFAULT_SOLVER


def test_backends_are_built_once_per_spec_agents_and_solver() -> None:
    assert backend_for(SPEC, 2, "sqp-corridor") is backend_for(SPEC, 2, "sqp-corridor")
    assert backend_for(SPEC, 2, "sqp-corridor") is not backend_for(SPEC, 3, "sqp-corridor")
    with pytest.raises(ValueError, match="unknown solver"):
        backend_for(SPEC, 2, "magic")


def test_solutions_are_finite_within_bounds_and_warm_started_from_the_last_one() -> None:
    solver = NmpcSolver(SPEC, 2, "sqp-corridor")
    x, refs, u_prev = _two_agents()
    first = solver.solve(x, refs, u_prev)
    assert first.success and not first.fallback
    assert first.plan.shape == (SPEC.horizon + 1, 2, NX) and first.inputs.shape == (12, 2, 3)
    assert np.all(np.isfinite(first.plan)) and np.all(np.isfinite(first.inputs))
    b = SPEC.input_bounds
    assert np.all(np.abs(first.inputs[..., :2]) <= b.roll_max + 1e-9)
    assert np.all((first.inputs[..., 2] >= b.thrust_min) & (first.inputs[..., 2] <= b.thrust_max))
    assert solver.last is first
    second = solver.solve(first.plan[1], refs, first.command)
    assert second.success


def test_stage_references_and_bad_shapes() -> None:
    solver = NmpcSolver(SPEC, 2, "sqp-corridor")
    x, refs, u_prev = _two_agents()
    staged = np.broadcast_to(refs, (SPEC.horizon, 2, NX))
    assert solver.solve(x, staged, u_prev).success
    with pytest.raises(ValueError, match="refs must be"):
        solver.solve(x, refs[:, :3], u_prev)


@pytest.mark.parametrize("solver_name", ["sqp-corridor", "ipopt"])
def test_an_impossible_deadline_gives_the_flagged_fallback_and_finite_inputs(
    solver_name: str,
) -> None:
    rushed = dataclasses.replace(SPEC, time_budget=1e-6)
    solver = NmpcSolver(rushed, 2, solver_name)
    x, refs, u_prev = _two_agents()
    first = solver.solve(x, refs, u_prev)
    assert first.fallback and not first.success and "deadline" in first.status
    assert "hover" in first.status
    assert np.allclose(first.command, HOVER)
    second = solver.solve(x, refs, u_prev)
    assert second.fallback and "shifted" in second.status
    for solution in (first, second):
        assert np.all(np.isfinite(solution.plan)) and np.all(np.isfinite(solution.inputs))


def test_a_poisoned_warm_start_never_reaches_the_output() -> None:
    solver = NmpcSolver(SPEC, 2, "sqp-corridor")
    x, refs, u_prev = _two_agents()
    bad = Plan(np.full((SPEC.horizon + 1, 2, NX), np.nan), np.full((SPEC.horizon, 2, 3), np.nan))
    solution = solver.solve(x, refs, u_prev, warm_start=bad)
    assert np.all(np.isfinite(solution.plan)) and np.all(np.isfinite(solution.inputs))


def test_reset_starts_cold_and_warm_up_leaves_no_plan() -> None:
    solver = NmpcSolver(SPEC, 2, "sqp-corridor")
    solver.warm_up()
    assert solver.last is None
    x, refs, u_prev = _two_agents()
    solver.solve(x, refs, u_prev)
    solver.reset()
    assert solver.last is None


def test_the_benchmark_names_the_same_solvers_without_loading_them() -> None:
    from cnmpc_node import bench_solver

    assert bench_solver.SOLVER_NAMES == SOLVER_NAMES
    assert bench_solver.DEFAULT_SOLVER == DEFAULT_SOLVER


def test_the_benchmark_names_the_baseline_solvers_that_exist() -> None:
    from cnmpc_node import bench_solver
    from cnmpc_node.solver import BASELINE_SOLVERS

    assert bench_solver.BASELINE_SOLVERS == BASELINE_SOLVERS
    assert not set(BASELINE_SOLVERS) & set(SOLVER_NAMES)  # not offered to a Fleet


def test_ipopt_warm_passes_its_multipliers_back_and_forgets_them_after_a_fallback() -> None:
    """Re-solving the same problem from its own primal-dual solution takes a few iterations;
    the first solve has no multipliers and uses the plain solver."""
    solver = NmpcSolver(SPEC, 2, "ipopt-warm")
    x, refs, u_prev = _two_agents()
    first = solver.solve(x, refs, u_prev)
    assert first.success and solver.backend._multipliers is not None  # type: ignore[attr-defined]
    again = solver.solve(x, refs, u_prev, warm_start=first.as_plan())
    assert again.success and again.iterations <= max(3, first.iterations // 2)
    solver.reset()
    assert solver.backend._multipliers is None  # type: ignore[attr-defined]


def test_the_fallback_brakes_when_the_shifted_plan_no_longer_clears_a_pair() -> None:
    """A disturbance pushed the agents onto the previous plan's path of each other: the
    shifted plan would bring them closer, the braking plan stops them where they are."""
    solver = NmpcSolver(SPEC, 2, "sqp-corridor")
    x, refs, u_prev = _two_agents()
    solver.solve(x, refs, u_prev)
    pushed = x.copy()
    pushed[:, :3] = [[0.7, 0.0, 1.0], [2.3, 0.0, 1.0]]  # 1.6 m apart, flying head-on
    pushed[:, 3:6] = [[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]]
    shifted = shifted_plan(solver.model, solver.last.as_plan(), pushed)  # type: ignore[union-attr]
    gap = np.linalg.norm(shifted.states[:, 0, :3] - shifted.states[:, 1, :3], axis=1)
    assert np.min(gap) < SPEC.r_safe  # flying the old plan from here would collide
    fallback = solver.fallback(pushed, "test", 0, 0.0)
    assert fallback.fallback and "brake" in fallback.status
    gap = np.linalg.norm(fallback.plan[:, 0, :3] - fallback.plan[:, 1, :3], axis=1)
    assert np.min(gap) >= SPEC.r_safe
    assert np.all(np.abs(fallback.plan[-1, :, 3:6]) < 0.3)  # about at rest at the end

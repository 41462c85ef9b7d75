"""The optimal control problem: cost, dynamics rows, and active collision constraints."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from cnmpc_fleet.spec.model import NmpcSpec
from cnmpc_node.model import NU, NX, ModelParameters, NumericModel, hover_input
from cnmpc_node.ocp import build_ocp
from cnmpc_node.plan import hover_guess
from cnmpc_node.separation import chord_clearance, pair_indices
from cnmpc_node.solver import NmpcSolver
from cnmpc_node.sqp import CorridorSqp

SPEC = NmpcSpec(horizon=15, time_budget=60.0)
"""Behaviour, not speed: a budget no machine misses, so every solve here is the solver's."""
PARAMS = ModelParameters.from_spec(SPEC)
MODEL = NumericModel(PARAMS, SPEC.sampling_time)
HOVER = hover_input(PARAMS)


def _hover_at(positions: np.ndarray) -> np.ndarray:
    x = np.zeros((len(positions), NX))
    x[:, :3] = positions
    return x


def _evaluate(ocp, w: np.ndarray, p: np.ndarray) -> tuple[float, np.ndarray]:
    f = ca.Function("fg", [ocp.nlp["x"], ocp.nlp["p"]], [ocp.nlp["f"], ocp.nlp["g"]])
    cost, rows = f(w, p)
    return float(cost), np.asarray(rows).ravel()


def test_cost_is_zero_and_dynamics_hold_when_hovering_on_the_reference() -> None:
    agents, N = 3, SPEC.horizon
    x = _hover_at(np.array([[0.0, 0.0, 1.0], [2.0, 0.0, 1.0], [0.0, 2.0, 1.0]]))
    ocp = build_ocp(SPEC, agents)
    plan = hover_guess(MODEL, x, N)
    refs = np.broadcast_to(x, (N, agents, NX))
    p = ocp.layout.pack_p(x, np.tile(HOVER, (agents, 1)), refs)
    cost, rows = _evaluate(ocp, ocp.layout.pack_w(plan.states, plan.inputs), p)
    assert cost == pytest.approx(0.0, abs=1e-12)
    dynamics = np.isclose(ocp.lbg, 0.0) & np.isclose(ocp.ubg, 0.0)
    assert np.allclose(rows[dynamics], 0.0, atol=1e-12)
    assert np.all(rows[~dynamics] >= ocp.lbg[~dynamics])
    moved = refs.copy()
    moved[..., 0] += 1.0
    off_cost, _ = _evaluate(
        ocp,
        ocp.layout.pack_w(plan.states, plan.inputs),
        ocp.layout.pack_p(x, np.tile(HOVER, (agents, 1)), moved),
    )
    assert off_cost == pytest.approx(SPEC.weights.state[0] * N * agents)


def _head_on(offset: float = 0.02) -> tuple[np.ndarray, np.ndarray]:
    """Two agents 3 m apart sent through each other (a small lateral offset picks a side)."""
    x = _hover_at(np.array([[-1.5, 0.0, 1.0], [1.5, offset, 1.0]]))
    refs = _hover_at(np.array([[1.5, 0.0, 1.0], [-1.5, offset, 1.0]]))
    return x, refs


def test_exact_collision_constraint_is_active_when_agents_are_sent_through_each_other() -> None:
    ocp = build_ocp(SPEC, 2)
    x, refs = _head_on()
    solver = ca.nlpsol(
        "s", "ipopt", ocp.nlp, {"ipopt": {"print_level": 0, "sb": "yes"}, "print_time": False}
    )
    guess = hover_guess(MODEL, x, SPEC.horizon)
    p = ocp.layout.pack_p(x, np.tile(HOVER, (2, 1)), np.broadcast_to(refs, (SPEC.horizon, 2, NX)))
    result = solver(
        x0=ocp.layout.pack_w(guess.states, guess.inputs),
        p=p,
        lbx=ocp.lbw,
        ubx=ocp.ubw,
        lbg=ocp.lbg,
        ubg=ocp.ubg,
    )
    assert solver.stats()["success"]
    states, _ = ocp.layout.unpack_w(np.asarray(result["x"]).ravel(), x)
    d = states[:, 0, :3] - states[:, 1, :3]
    R = ocp.radius
    # The chord row d_k . d_{k+1} >= R^2 is the one that binds, between two samples.
    assert np.min(np.einsum("kj,kj->k", d[:-1], d[1:])) == pytest.approx(R * R, abs=1e-4)
    assert R - 1e-4 <= chord_clearance(states, pair_indices(2)) <= R + 0.05
    collision = ~(np.isclose(ocp.lbg, 0.0) & np.isclose(ocp.ubg, 0.0))
    assert np.max(np.abs(np.asarray(result["lam_g"]).ravel()[collision])) > 1e-3


@pytest.mark.parametrize("iterations", [1, 2])
def test_corridor_solver_presses_agents_against_the_separation_they_may_not_cross(
    iterations: int,
) -> None:
    """One iteration per solve (a real-time iteration) presses a head-on pair against R.
    With two (the default, `sqp.MIN_ITERATIONS`) the iterates move towards the tie-break's
    own fixed point, a wider pass (1.24 m measured for R = 0.83 m; 1.42 m iterated to
    convergence): still safe, not pressed, and crowds arrive sooner with it."""
    solver = NmpcSolver(SPEC, 2, "sqp-corridor")
    backend = solver.backend
    assert isinstance(backend, CorridorSqp)
    kept = backend.min_iterations
    backend.min_iterations = iterations
    try:
        x, refs = _head_on(offset=0.0)
        for _ in range(8):
            solution = solver.solve(x, refs, np.tile(HOVER, (2, 1)))
            assert solution.success
    finally:
        backend.min_iterations = kept
    clearance = chord_clearance(solution.plan, pair_indices(2))
    widest = 0.05 if iterations == 1 else 0.6
    assert backend.radius <= clearance < backend.radius + widest


def test_input_bounds_are_the_spec_bounds() -> None:
    ocp = build_ocp(SPEC, 2)
    b = SPEC.input_bounds
    first = ocp.lbw[:NU], ocp.ubw[:NU]
    assert np.allclose(first[0], [-b.roll_max, -b.pitch_max, b.thrust_min])
    assert np.allclose(first[1], [b.roll_max, b.pitch_max, b.thrust_max])


def test_only_agents_whose_first_step_moved_far_get_a_second_qp() -> None:
    """The second SQP iteration re-solves only the agents the first one moved by at least
    `sqp.REFINE_ABOVE`; a solve in which no agent moves that far stops after one."""
    solver = NmpcSolver(SPEC, 3, "sqp-corridor")
    backend = solver.backend
    assert isinstance(backend, CorridorSqp)
    solved: list[int] = []
    agent_qp = backend._agent_qp

    def counting(*args: np.ndarray) -> np.ndarray | None:
        solved.append(len(solved))
        return agent_qp(*args)

    backend._agent_qp = counting  # type: ignore[method-assign]
    # Two agents sent through each other, a third far away asked to move 0.3 m (its first
    # step changes its inputs by about 0.14, measured).
    x = _hover_at(np.array([[-1.5, 0.0, 1.0], [1.5, 0.02, 1.0], [0.0, 8.0, 1.0]]))
    refs = _hover_at(np.array([[1.5, 0.0, 1.0], [-1.5, 0.02, 1.0], [0.3, 8.0, 1.0]]))
    solution = solver.solve(x, refs, np.tile(HOVER, (3, 1)))
    assert solution.success and solution.iterations == 2
    assert len(solved) == 3 + 2
    solved.clear()
    # All three asked to move 0.1 m: nobody's inputs change that far, one iteration.
    solver.reset()
    near = x.copy()
    near[:, 0] += 0.1
    solution = solver.solve(x, near, np.tile(HOVER, (3, 1)))
    assert solution.success and solution.iterations == 1
    assert len(solved) == 3

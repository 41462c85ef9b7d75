"""Where the corridors split a tight crowd: the offset rule and the coordinator behind it."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from cnmpc_fleet.spec.model import NmpcSpec
from cnmpc_node.coordinator import START_GAP, Coordinator, block_basis
from cnmpc_node.model import NX, ModelParameters, hover_input
from cnmpc_node.separation import (
    all_pair_slots,
    chord_clearance,
    corridor_rows,
    pair_indices,
    relative_positions,
    split_at,
    split_planes,
    stagewise_clearance,
)
from cnmpc_node.solver import NmpcSolver, build_backend
from cnmpc_node.sqp import CorridorSqp

SPEC = NmpcSpec(horizon=15, time_budget=60.0)
"""Behaviour, not speed: a budget no machine misses."""
HOVER = hover_input(ModelParameters.from_spec(SPEC))


def _row_slack(rows: np.ndarray, states: np.ndarray) -> np.ndarray:
    return np.einsum("kard,kad->kar", rows[..., :3], states[1:, :, :3]) - rows[..., 3]


def _middles(states: np.ndarray, pairs: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    p = states[..., :3]
    return 0.5 * (p[:, pairs[0]] + p[:, pairs[1]])


def test_splitting_at_the_plans_own_middles_is_the_midpoint_split() -> None:
    rng = np.random.default_rng(3)
    states = np.zeros((9, 4, NX))
    states[..., :3] = rng.uniform(-3.0, 3.0, (9, 4, 3))
    pairs = pair_indices(4)
    goals = relative_positions(states[-1:], pairs)[0]
    planes = split_planes(states, pairs, goals, 0.85)
    assert np.array_equal(split_at(planes, _middles(states, pairs)), planes)


@settings(max_examples=100, deadline=None)
@given(
    arrays(np.float64, (4, 2, 3), elements=st.floats(-3.0, 3.0, allow_nan=False)),
    arrays(np.float64, (4, 1, 3), elements=st.floats(-3.0, 3.0, allow_nan=False)),
    st.floats(0.0, 1.5),
)
def test_rows_split_at_any_middle_still_imply_the_3d_distance(
    positions: np.ndarray, middle: np.ndarray, tie_break: float
) -> None:
    """The two rows of a pair share one offset wherever it is: a plan keeping both keeps
    ``R`` along every chord (from the second interval on: stage 0 is measured)."""
    states = np.zeros((4, 2, NX))
    states[..., :3] = positions
    pairs = pair_indices(2)
    radius = 0.85
    planes = split_at(
        split_planes(states, pairs, np.array([[1.0, 2.0, -0.5]]), radius, tie_break), middle
    )
    rows = corridor_rows(planes, pairs, all_pair_slots(2), radius)
    if np.all(_row_slack(rows, states) >= 0.0):
        assert np.min(stagewise_clearance(states, pairs)[1:]) >= radius - 1e-9


def test_a_move_that_keeps_the_coupled_rows_keeps_the_rows_split_at_its_middles() -> None:
    """The coordinator's predicted move keeps ``n . (q_i - q_l) >= R``; split at its
    middles, each agent's own rows hold on it, so every agent's QP can make that move. The
    same move breaks the rows split at the current plan's middles (they pin the pairs)."""
    agents, N, radius = 4, 10, 0.85
    pairs = pair_indices(agents)
    plan = np.zeros((N + 1, agents, NX))
    plan[..., 0] = 0.9 * np.arange(agents)
    planes = split_planes(plan, pairs, relative_positions(plan[-1:], pairs)[0], radius)
    slots = all_pair_slots(agents)
    together = plan.copy()
    together[..., 0] += 0.1 * np.arange(N + 1)[:, None]  # the file moves as one, 1 m/s
    assert np.all(
        _row_slack(
            corridor_rows(split_at(planes, _middles(together, pairs)), pairs, slots, radius),
            together,
        )
        >= -1e-9
    )
    assert np.any(_row_slack(corridor_rows(planes, pairs, slots, radius), together) < -0.1)
    squeezed = together.copy()
    squeezed[5:, 1, 0] -= 0.1  # agent 1 closes in on agent 0: 0.8 m < R
    slack = _row_slack(
        corridor_rows(split_at(planes, _middles(squeezed, pairs)), pairs, slots, radius), squeezed
    )
    broken = slack < -1e-9
    assert np.any(broken[:, 0]) and np.any(broken[:, 1])  # both sides of the pair (0, 1)


def test_agents_flying_in_file_from_rest_all_get_going_with_the_coordinator() -> None:
    """Three agents at rest 0.9 m apart in a line, all asked 2 m further along it (R is
    0.83 m). Split at the plan's middles, the two behind can close in by under 4 cm each in
    the first solve and stay put; split where the coordinator predicts the pairs, they
    follow the leader, and the plan still keeps every chord clear."""
    x = np.zeros((3, NX))
    x[:, 0] = [0.0, 0.9, 1.8]
    x[:, 2] = 1.0
    refs = x.copy()
    refs[:, 0] += 2.0
    ends = {}
    for coordinate in (False, True):
        backend = build_backend(SPEC, 3, "sqp-corridor")
        assert isinstance(backend, CorridorSqp)
        backend.coordinate = coordinate
        solution = NmpcSolver(SPEC, 3, "sqp-corridor", backend=backend).solve(
            x, refs, np.tile(HOVER, (3, 1))
        )
        assert solution.success
        assert chord_clearance(solution.plan, pair_indices(3)) >= backend.radius - 1e-6
        ends[coordinate] = solution.plan[-1, :, 0] - x[:, 0]
    assert np.all(ends[False][:2] < 0.05) and ends[False][2] > 1.0
    assert np.all(ends[True][:2] > 0.5)


def test_the_coordinator_runs_only_for_a_tight_crowd_at_rest_that_still_has_to_go() -> None:
    pairs = pair_indices(3)
    coordinator = Coordinator(SPEC.horizon, 3, pairs, (1e6, 1e4))
    radius = 0.83
    x = np.zeros((3, NX))
    x[:, 0] = [0.0, radius + START_GAP - 0.01, 5.0]
    goals = x[:, :3] + [1.0, 0.0, 0.0]
    assert coordinator.due(x, goals, radius)
    apart = x.copy()
    apart[1, 0] = radius + START_GAP + 0.01
    assert not coordinator.due(apart, goals, radius)
    moving = x.copy()
    moving[:2, 3] = 1.0
    assert not coordinator.due(moving, goals, radius)  # one agent at rest: no pair is
    one_moving = x.copy()
    one_moving[1, 3] = 1.0  # two agents at rest (0 and 2) but not the tight pair (0, 1)
    assert not coordinator.due(one_moving, goals, radius)
    assert not coordinator.due(x, x[:, :3] + [0.3, 0.0, 0.0], radius)
    assert not Coordinator(SPEC.horizon, 1, pair_indices(1), (1e6, 1e4)).due(
        x[:1], goals[:1], radius
    )


def test_the_block_basis_holds_each_input_over_its_block() -> None:
    basis = block_basis(7, 3)
    assert basis.shape == (21, 9)
    z = np.arange(9, dtype=float)
    per_stage = (basis @ z).reshape(7, 3)
    assert np.array_equal(per_stage[0], [0.0, 1.0, 2.0])
    assert np.array_equal(per_stage[-1], [6.0, 7.0, 8.0])
    assert len({tuple(row) for row in per_stage}) == 3

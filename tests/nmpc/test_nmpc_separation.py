"""Separation geometry: closest points, the margin, and the corridors' safety argument."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from cnmpc_fleet.spec.model import InputBounds, NmpcSpec
from cnmpc_node.model import NX
from cnmpc_node.separation import (
    acceleration_bound,
    all_pair_slots,
    between_sample_margin,
    closest_points,
    corridor_rows,
    pair_indices,
    relative_positions,
    split_planes,
    stagewise_clearance,
)

SPEC = NmpcSpec()
segments = arrays(np.float64, (2, 3), elements=st.floats(-5.0, 5.0, allow_nan=False))


@settings(max_examples=200, deadline=None)
@given(segments, st.booleans())
def test_closest_point_of_a_chord_matches_a_dense_search(p: np.ndarray, degenerate: bool) -> None:
    if degenerate:
        p[1] = p[0]
    s = np.linspace(0.0, 1.0, 2001)[:, None]
    brute = float(np.min(np.linalg.norm(p[0] + s * (p[1] - p[0]), axis=1)))
    found = float(np.linalg.norm(closest_points(p[0], p[1])))
    assert brute - 0.01 <= found <= brute + 1e-4  # chords under 3e-5 m count as points


def test_stagewise_clearance_sees_a_crossing_between_two_samples() -> None:
    states = np.zeros((2, 2, NX))
    states[:, 0, :2] = [[-1.0, 0.1], [1.0, 0.1]]
    states[:, 1, :2] = [[1.0, -0.1], [-1.0, -0.1]]
    assert np.linalg.norm(states[0, 0, :3] - states[0, 1, :3]) > 2.0
    assert stagewise_clearance(states, pair_indices(2))[0, 0] == pytest.approx(0.2)


def test_margin_follows_from_the_thrust_and_tilt_limits() -> None:
    # |T b - g e3| at T = 16, tilt acos(cos 0.4 cos 0.4), plus drag 0.2 * 6 m/s.
    g = 9.81
    tilt = math.acos(math.cos(0.4) ** 2)
    expected = math.sqrt(16**2 + g**2 - 2 * 16 * g * math.cos(tilt)) + 0.2 * 6.0
    assert math.isclose(acceleration_bound(SPEC), expected)
    assert math.isclose(between_sample_margin(SPEC), 2 * expected * 0.1**2 / 8)
    gentle = dataclasses.replace(SPEC, input_bounds=InputBounds(thrust_max=12.0))
    assert between_sample_margin(gentle) < between_sample_margin(SPEC)


def _random_safe_plan(rng: np.random.Generator, agents: int, N: int) -> np.ndarray:
    """Agents on a wide grid drifting slowly: every pair stays several metres apart."""
    states = np.zeros((N + 1, agents, NX))
    start = 4.0 * np.stack([np.arange(agents), rng.integers(0, 3, agents), np.zeros(agents)], 1)
    velocity = rng.uniform(-0.5, 0.5, (agents, 3))
    for k in range(N + 1):
        states[k, :, :3] = start + 0.1 * k * velocity
    return states


def test_corridors_of_a_safe_plan_hold_on_it_and_imply_the_pairwise_constraint() -> None:
    rng = np.random.default_rng(7)
    agents, N, radius = 5, 12, 1.0
    pairs = pair_indices(agents)
    plan = _random_safe_plan(rng, agents, N)
    goals = relative_positions(plan[-1:], pairs)[0]
    rows = corridor_rows(
        split_planes(plan, pairs, goals, radius), pairs, all_pair_slots(agents), radius
    )
    slack = np.einsum("kard,kad->kar", rows[..., :3], plan[1:, :, :3]) - rows[..., 3]
    assert np.all(slack >= -1e-9)
    # Any plan that keeps every row keeps every pair's chords at least `radius` apart.
    checked = 0
    for _ in range(200):
        moved = plan + rng.normal(0.0, 0.6, plan.shape) * np.r_[np.ones(3), np.zeros(5)]
        moved[0] = plan[0]
        keeps = np.einsum("kard,kad->kar", rows[..., :3], moved[1:, :, :3]) - rows[..., 3]
        if np.all(keeps >= 0):
            checked += 1
            assert np.min(stagewise_clearance(moved, pairs)) >= radius - 1e-9
    assert checked > 20


def test_a_near_pair_whose_goal_lies_behind_its_plane_gets_it_turned_one_way() -> None:
    N, radius = 10, 1.0
    states = np.zeros((N + 1, 2, NX))
    states[:, 0, 0] = -0.75
    states[:, 1, 0] = 0.75
    pairs = pair_indices(2)
    goal = np.array([[2.0, 0.0, 0.0]])  # agent 0 wants to end on the far side of agent 1
    planes = split_planes(states, pairs, goal, radius)
    normals = planes[..., :3]
    assert np.allclose(np.linalg.norm(normals, axis=-1), 1.0)
    assert abs(normals[0, 0, 1]) < 1e-12  # the first interval is not turned
    assert np.all(normals[1:, 0, 1] != 0.0)  # later ones are, all to the same side
    assert len({np.sign(n) for n in normals[1:, 0, 1]}) == 1
    assert np.all(np.diff(np.abs(normals[:, 0, 1])) > 0)  # turned more, further ahead
    far = states.copy()
    far[:, 1, 0] = 5.0
    assert np.allclose(split_planes(far, pairs, goal, radius)[..., 1], 0.0)


def test_a_stacked_pair_is_split_by_a_horizontal_plane_and_keeps_its_3d_distance() -> None:
    """Agents one above the other: the plane's normal is vertical, the rows hold on the
    plan, and whatever keeps the rows keeps the 3D distance (not only the horizontal one)."""
    N, radius = 6, 0.85
    states = np.zeros((N + 1, 2, NX))
    states[:, 0, :3] = [0.0, 0.0, 1.0]
    states[:, 1, :3] = [0.01, 0.0, 2.0]
    pairs = pair_indices(2)
    planes = split_planes(states, pairs, np.array([[0.0, 0.0, -1.0]]), radius, tie_break=0.0)
    assert np.all(planes[:, 0, 2] < -0.99)  # n = (p_0 - p_1) / |.| points down
    rows = corridor_rows(planes, pairs, all_pair_slots(2), radius)
    slack = np.einsum("kard,kad->kar", rows[..., :3], states[1:, :, :3]) - rows[..., 3]
    assert np.all(slack >= -1e-9)


def test_a_stacked_pair_that_must_swap_heights_gets_its_plane_tilted_sideways() -> None:
    N, radius = 10, 0.85
    states = np.zeros((N + 1, 2, NX))
    states[:, 0, :3] = [0.0, 0.0, 1.0]
    states[:, 1, :3] = [0.0, 0.0, 2.0]
    pairs = pair_indices(2)
    goal = np.array([[0.0, 0.0, 1.0]])  # agent 0 must end above agent 1
    normals = split_planes(states, pairs, goal, radius)[..., :3]
    assert np.allclose(np.linalg.norm(normals, axis=-1), 1.0)
    assert np.allclose(normals[0, 0], [0.0, 0.0, -1.0])
    horizontal = np.linalg.norm(normals[:, 0, :2], axis=-1)
    assert np.all(np.diff(horizontal) > 0) and horizontal[-1] > 0.6  # 0.675 rad at k = 9


@settings(max_examples=100, deadline=None)
@given(
    arrays(np.float64, (4, 2, 3), elements=st.floats(-3.0, 3.0, allow_nan=False)),
    st.floats(0.0, 1.5),
)
def test_rows_of_any_orientation_imply_the_3d_distance_along_every_chord(
    positions: np.ndarray, tie_break: float
) -> None:
    """Whatever the planes (tilted, turned), a plan keeping its rows keeps ``R`` in 3D.

    The rows bind stages 1..N; stage 0 is the measured state, so the first interval's left
    end is not the plan's to keep and the check starts at the second interval."""
    states = np.zeros((4, 2, NX))
    states[..., :3] = positions
    pairs = pair_indices(2)
    radius = 0.85
    rows = corridor_rows(
        split_planes(states, pairs, np.array([[1.0, 2.0, -0.5]]), radius, tie_break),
        pairs,
        all_pair_slots(2),
        radius,
    )
    slack = np.einsum("kard,kad->kar", rows[..., :3], states[1:, :, :3]) - rows[..., 3]
    if np.all(slack >= 0.0):
        assert np.min(stagewise_clearance(states, pairs)[1:]) >= radius - 1e-9

"""The compiled per-iteration pieces of sqp-corridor (condense.c) against their numpy originals.

Each piece must give what numpy gives, to rounding: the QPs' Hessians, gradients and
sensitivities, the corridor and terminal rows, the planes and the safety check. Without the
library the solver takes the numpy path (and says so), which the recorded-solve test replays
too (``test_nmpc_recorded.py``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cnmpc_fleet.spec.model import NmpcSpec
from cnmpc_node import native, separation
from cnmpc_node.assembly import QpAssembly, linearise
from cnmpc_node.condensed import CostMatrices, Rollout, agent_costs, linearised_rows
from cnmpc_node.model import NU, NX, ModelParameters, hover_input
from cnmpc_node.sqp import PLAN_BAND, SAFETY_TOLERANCE, CorridorSqp

RELATIVE = 1e-12
"""Largest difference of a compiled result from numpy's, relative to the largest entry."""


def _built() -> None:
    if not native.kernel_path("condense").exists():
        pytest.skip("condense.c is not built (make build-native builds it, about a second)")


def _close(compiled: np.ndarray, expected: np.ndarray) -> None:
    assert compiled.shape == expected.shape
    scale = max(float(np.max(np.abs(expected))), 1e-300)
    assert float(np.max(np.abs(compiled - expected))) <= RELATIVE * scale


def _problem(agents: int, N: int, seed: int) -> tuple[CorridorSqp, dict[str, np.ndarray]]:
    """A solver and one of its iterations' inputs: agents 1.5 m apart on a line, flying
    random inputs near hover towards random goals (some pairs close, some swapping)."""
    spec = NmpcSpec(horizon=N)
    backend = CorridorSqp(spec, agents)
    rng = np.random.default_rng(seed)
    x0 = np.zeros((agents, NX))
    x0[:, 0] = 1.5 * np.arange(agents)
    x0[:, 2] = 2.0 + rng.uniform(-0.3, 0.3, agents)
    x0[:, 3:6] = rng.uniform(-0.5, 0.5, (agents, 3))
    params = ModelParameters.from_spec(spec)
    inputs = hover_input(params) + rng.uniform(-0.2, 0.2, (N, agents, NU))
    refs = np.zeros((N, agents, NX))
    refs[:, :, :3] = x0[::-1, :3] + rng.uniform(-0.5, 0.5, (agents, 3))
    u_prev = hover_input(params) + rng.uniform(-0.1, 0.1, (agents, NU))
    states = backend.model.rollout(x0, inputs)
    radius = backend._radius(states) + PLAN_BAND
    d_goal = separation.relative_positions(refs[-1:], backend.pairs)[0]
    problem = {"x0": x0, "inputs": inputs, "refs": refs, "u_prev": u_prev, "states": states}
    return backend, problem | {"radius": radius, "d_goal": d_goal}


@pytest.mark.parametrize(("agents", "N"), [(1, 20), (3, 20), (7, 20), (4, 13)])
def test_the_compiled_qps_are_numpys(agents: int, N: int) -> None:
    _built()
    backend, p = _problem(agents, N, seed=agents + N)
    assembly = backend.assembly
    assert assembly.compiled
    compiled = assembly(p["x0"], p["inputs"], p["states"], p["refs"], p["u_prev"])
    G = Rollout(ModelParameters.from_spec(NmpcSpec(horizon=N)), 0.1, N).sensitivities(
        p["x0"], p["inputs"]
    )
    expected = linearise(assembly.cost, G, p["states"], p["inputs"], p["refs"], p["u_prev"])
    for name in ("H", "g", "positions", "end"):
        _close(getattr(compiled, name), getattr(expected, name))


def test_the_compiled_rows_are_numpys_for_a_subset_of_agents() -> None:
    """Agents 0, 2, 3 of five: their slots, the signs of their pairs, empty rows after the
    last stage, the terminal rows, and the rows' slack and targets."""
    _built()
    backend, p = _problem(5, 20, seed=3)
    ids = np.array([0, 2, 3])
    states, own = p["states"], p["states"][:, ids]
    qps = backend.assembly(
        p["x0"][ids], p["inputs"][:, ids], own, p["refs"][:, ids], p["u_prev"][ids]
    )
    planes = separation.split_planes(states, backend.pairs, p["d_goal"], p["radius"])
    compiled = backend.assembly.rows(
        planes, backend.pairs, backend.slots[ids], p["radius"], ids, own, qps, 0.01, 1e-3
    )
    rows = separation.corridor_rows(planes, backend.pairs, backend.slots[ids], p["radius"], ids)
    expected = linearised_rows(rows, own, qps.positions, qps.end, 0.01, 1e-3)
    for got, want in zip(compiled[:3], expected[:3], strict=True):
        _close(got, want)
    assert np.array_equal(compiled[3], expected[3])
    assert not np.all(expected[3]) and np.any(expected[1] > 0.0)  # empty rows, rows to move


def test_the_compiled_planes_are_numpys_flat_turned_and_stacked() -> None:
    """A pair whose chord passes through the origin (flat: the normal across the motion), a
    stacked pair (nearly vertical normals, which tilt towards x) and swapping pairs whose
    planes turn (their goals lie behind them)."""
    _built()
    backend, p = _problem(4, 20, seed=5)
    states = p["states"].copy()
    states[:, 1, :3] = states[:, 0, :3] + [0.0, 0.0, 0.9]  # 1 stacked on 0
    states[:, 2, :3] = np.linspace([-1.0, 0.0, 0.0], [1.0, 0.0, 0.0], len(states))
    states[:, 3, :3] = -states[:, 2, :3]  # the chord of (2, 3) through the origin
    pairs = backend.pairs
    d_goal = -separation.relative_positions(states[:1], pairs)[0]  # every pair swaps
    radius = backend._radius(states) + PLAN_BAND
    for tie_break in (0.0, separation.TIE_BREAK_ANGLE):
        compiled = backend.assembly.planes(states, pairs, d_goal, radius, tie_break)
        expected = separation.split_planes(states, pairs, d_goal, radius, tie_break)
        _close(compiled, expected)
    straight = separation.split_planes(states, pairs, d_goal, radius, 0.0)
    assert not np.allclose(straight[..., :3], expected[..., :3])  # some planes turned


def test_the_compiled_safety_check_is_numpys() -> None:
    _built()
    backend, p = _problem(4, 20, seed=7)
    states = p["states"]
    radius = backend._radius(states)
    squeezed = states.copy()
    squeezed[10:, 1, :3] = squeezed[10:, 0, :3] + [0.3, 0.0, 0.0]
    broken = states.copy()
    broken[5, 2, 4] = np.nan
    verdicts = []
    for candidate in (states, squeezed, broken):
        compiled = backend.assembly.is_safe(candidate, backend.pairs, radius, SAFETY_TOLERANCE)
        clearance = separation.stagewise_clearance(candidate, backend.pairs)
        expected = bool(
            np.all(np.isfinite(candidate)) and np.all(clearance >= radius - SAFETY_TOLERANCE)
        )
        assert compiled is expected
        verdicts.append(compiled)
    assert verdicts == [True, False, False]


def test_the_compiled_costs_are_numpys() -> None:
    _built()
    backend, p = _problem(6, 20, seed=11)
    compiled = backend.assembly.costs(p["states"], p["inputs"], p["refs"], p["u_prev"])
    expected = agent_costs(backend.cost, p["states"], p["inputs"], p["refs"], p["u_prev"])
    _close(compiled, expected)
    assert np.all(expected > 0.0)


def test_an_argument_passed_again_is_read_again_and_a_copy_is_never_reused() -> None:
    """The kernels keep the address of an array passed as it was (the same buffers come back
    every iteration): its contents changed in place are what the next call reads. An argument
    that had to be copied (not contiguous) is copied again, so a change to its source shows."""
    _built()
    backend, p = _problem(4, 20, seed=13)
    states, inputs, u_prev = p["states"].copy(), p["inputs"].copy(), p["u_prev"].copy()
    refs_by_agent = np.ascontiguousarray(p["refs"].transpose(1, 0, 2))
    refs = refs_by_agent.transpose(1, 0, 2)  # (N, agents, 8) but not contiguous: copied
    assert not refs.flags.c_contiguous
    costs = backend.assembly.costs
    first = costs(states, inputs, refs, u_prev).copy()
    _close(first, agent_costs(backend.cost, states, inputs, refs, u_prev))
    states[5:, 1, :3] += 0.7  # the same array, changed in place
    refs_by_agent[2, :, 0] -= 1.3  # the copied argument's source, changed in place
    again = costs(states, inputs, refs, u_prev)
    expected = agent_costs(backend.cost, states, inputs, refs, u_prev)
    _close(again, expected)
    assert again[1] != first[1] and again[2] != first[2] and again[0] == first[0]
    radius = p["radius"].copy()
    assert backend.assembly.is_safe(p["states"], backend.pairs, radius, 0.0)
    radius[7, 2] = 50.0  # the same radius array, now out of reach for one pair
    assert not backend.assembly.is_safe(p["states"], backend.pairs, radius, 0.0)


def test_the_compiled_bounds_masks_inputs_and_trust_are_numpys_to_the_bit() -> None:
    """The iteration's glue in C (``_step``'s bounds, row masks and next inputs,
    ``_adapt_trust``'s factors) is numpy's by the same operations: equal, not close, since the
    predicted cost's thresholds and the trust regions would carry any difference on. Inputs
    at their limits, a subset of agents, scales at both limits and rows on the thresholds."""
    _built()
    backend, p = _problem(5, 20, seed=17)
    assembly, N = backend.assembly, 20
    ids = np.array([0, 2, 3])
    inputs = p["inputs"].copy()
    inputs[3, 2] = backend.u_lower[:NU]  # at the lower limit
    inputs[4, 3] = backend.u_upper[:NU]  # at the upper limit
    scale = np.array([1.0, 0.5, 1 / 16, 0.25, 0.125])
    compiled = assembly.bounds(ids, inputs, backend.trust, scale, backend.u_lower, backend.u_upper)
    assert compiled is not None
    U = inputs[:, ids].transpose(1, 0, 2).reshape(ids.size, NU * N)
    trust = backend.trust[None, :] * scale[ids, None]
    lbx = np.maximum(backend.u_lower[None, :] - U, -trust)
    ubx = np.maximum(np.minimum(backend.u_upper[None, :] - U, trust), lbx)
    for got, want in zip(compiled, (U, lbx, ubx), strict=True):
        assert np.array_equal(got, want)
    assert np.any(lbx == 0.0) and np.any(ubx == 0.0)  # the limits were reached

    rng = np.random.default_rng(4)
    slack = rng.uniform(-0.3, 0.5, (3, 70))
    slack[0, :4] = [-1e-9, -2e-9, 0.2, 0.2 - 1e-17]  # on and beside both thresholds
    real = rng.uniform(size=(3, 70)) < 0.8
    masks = assembly.masks(slack, real, 1e-9, 0.2)
    assert masks is not None
    assert np.array_equal(masks[0], (slack < -1e-9).astype(float))
    assert np.array_equal(masks[1], real & (slack < 0.2))
    assert masks[0].dtype == np.float64 and masks[1].dtype == np.bool_

    dU = rng.uniform(-0.1, 0.1, U.shape)
    stepped = assembly.step_inputs(ids, inputs, U, dU)
    expected = inputs.copy()
    expected[:, ids] = (U + dU).reshape(ids.size, N, NU).transpose(1, 0, 2)
    assert stepped is not None and np.array_equal(stepped, expected)

    states = p["states"]
    new_states = backend.model.rollout(p["x0"], stepped)
    before = agent_costs(backend.cost, states, inputs, p["refs"], p["u_prev"])
    after = agent_costs(backend.cost, new_states, stepped, p["refs"], p["u_prev"])
    predicted = np.zeros(5)
    predicted[ids] = (after - before)[ids] * np.array([1.0, 3.0, 1.05])  # agree, not, near
    limits = (1 / 16, 1.0)
    change = np.abs(predicted) + 1e-6 * (1.0 + before)
    mismatch = np.abs(after - before - predicted)
    factor = np.where(mismatch > 0.5 * change, 0.5, np.where(mismatch < 0.1 * change, 2.0, 1.0))
    want = np.minimum(np.maximum(scale * factor, limits[0]), limits[1])
    got = assembly.adapt_trust(
        states, inputs, new_states, stepped, p["refs"], p["u_prev"], predicted, scale.copy(), limits
    )
    assert got is not None and np.array_equal(got, want)
    assert set(factor) >= {0.5, 2.0}  # both ways, and the limits clipped
    in_place = scale.copy()
    args = (states, inputs, new_states, stepped, p["refs"], p["u_prev"], predicted)
    assert assembly.adapt_trust(*args, in_place, limits) is in_place
    assert np.array_equal(in_place, want)
    strided = np.repeat(scale, 2)[::2]  # not contiguous: a new array, the original untouched
    fresh = assembly.adapt_trust(*args, strided, limits)
    assert fresh is not strided and np.array_equal(fresh, want)
    assert np.array_equal(strided, scale)


def test_without_the_library_the_solver_assembles_in_numpy_and_says_so(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.setattr(native, "CACHE", tmp_path)
    monkeypatch.setattr(native, "_loaded", {})
    spec = NmpcSpec(horizon=20)
    assembly = QpAssembly(
        Rollout(ModelParameters.from_spec(spec), spec.sampling_time, 20),
        CostMatrices.from_spec(spec),
    )
    assert not assembly.compiled
    assert native.loaded()["condense"] is False
    assert "numpy" in native.summary(native.loaded(), tmp_path)
    backend, p = _problem(3, 20, seed=1)
    backend.assembly = assembly
    assert assembly.is_safe(p["states"], backend.pairs, p["radius"], 0.0) is None
    ids = np.arange(3)
    assert (
        assembly.bounds(
            ids, p["inputs"], backend.trust, np.ones(3), backend.u_lower, backend.u_upper
        )
        is None
    )
    assert assembly.masks(np.zeros((3, 4)), np.ones((3, 4), dtype=bool), 1e-9, 0.2) is None
    assert assembly.step_inputs(ids, p["inputs"], np.zeros((3, 60)), np.zeros((3, 60))) is None
    scale, states, refs, u_prev = np.ones(3), p["states"], p["refs"], p["u_prev"]
    trust_args = (states, p["inputs"], states, p["inputs"], refs, u_prev, np.zeros(3), scale)
    assert assembly.adapt_trust(*trust_args, (1 / 16, 1.0)) is None
    costs = assembly.costs(p["states"], p["inputs"], p["refs"], p["u_prev"])
    expected_costs = agent_costs(assembly.cost, p["states"], p["inputs"], p["refs"], p["u_prev"])
    assert np.array_equal(costs, expected_costs)
    planes = assembly.planes(p["states"], backend.pairs, p["d_goal"], p["radius"], 1.5)
    expected = separation.split_planes(p["states"], backend.pairs, p["d_goal"], p["radius"], 1.5)
    assert np.array_equal(planes, expected)


def test_the_kernels_key_holds_its_source_and_flags(monkeypatch: pytest.MonkeyPatch) -> None:
    path = native.kernel_path("condense")
    assert path.name.startswith("condense-") and path.parent == native.CACHE
    monkeypatch.setattr(native, "KERNEL_FLAGS", (*native.KERNEL_FLAGS, "-DOTHER"))
    assert native.kernel_path("condense") != path

"""The solver's answers on recorded problems stay what they were.

``data/sqp_recorded.npz`` holds solves recorded from closed-loop runs of shipped scenario
files (see ``record_sqp_problems.py``), mostly the busiest ones: repaired QPs, second
iterations, halved steps. Work that only makes ``sqp-corridor`` faster must return the same
plans, statuses and trust regions on them, up to rounding.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cnmpc_node import native
from cnmpc_node.plan import Plan
from cnmpc_node.sqp import CorridorSqp
from record_sqp_problems import FILES, SPEC

RECORDED = np.load(Path(__file__).with_name("data") / "sqp_recorded.npz")
INPUT_TOLERANCE = 1e-6
"""Largest difference [rad, m/s^2] of a replayed plan's inputs from the recorded ones."""


def _solves(name: str) -> list[dict[str, np.ndarray]]:
    solves: dict[int, dict[str, np.ndarray]] = {}
    for key in RECORDED.files:
        file, index, field = key.split("/")
        if file == name:
            solves.setdefault(int(index), {})[field] = RECORDED[key]
    return [solves[i] for i in sorted(solves)]


@pytest.mark.parametrize("path", ["compiled", "numpy"])
@pytest.mark.parametrize("name", FILES)
def test_recorded_solves_return_the_recorded_plans(
    name: str, path: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """With the compiled pieces of each iteration (condense.c) and without them (numpy)."""
    if path == "numpy":
        monkeypatch.setattr(native, "load_kernel", lambda name: None)
    elif not native.kernel_path("condense").exists():
        pytest.skip("condense.c is not built (make build-native builds it, about a second)")
    solves = _solves(name)
    assert len(solves) >= 5
    backend = CorridorSqp(SPEC, solves[0]["x0"].shape[0])
    assert backend.assembly.compiled is (path == "compiled")
    for number, solve in enumerate(solves):
        backend.trust_scale[:] = solve["trust"]
        guess = Plan(np.zeros((0,)), solve["guess"])
        result = backend.solve(solve["x0"], solve["refs"], solve["u_prev"], guess, float("inf"))
        assert result.plan is not None, f"{name} solve {number}: no plan"
        assert result.status == str(solve["status"]), f"{name} solve {number}"
        assert result.iterations == int(solve["iterations"]), f"{name} solve {number}"
        difference = float(np.max(np.abs(result.plan.inputs - solve["inputs"])))
        assert difference <= INPUT_TOLERANCE, f"{name} solve {number}: inputs off by {difference}"
        assert np.allclose(backend.trust_scale, solve["trust_after"]), f"{name} solve {number}"

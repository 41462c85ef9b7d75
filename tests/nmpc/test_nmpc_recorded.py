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

from cnmpc_node import native, sqp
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


@pytest.mark.parametrize("path", ["compiled", "dense-rows", "python-loop", "numpy"])
@pytest.mark.parametrize("name", FILES)
def test_recorded_solves_return_the_recorded_plans(
    name: str, path: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """With the compiled pieces of each iteration (condense.c, agentqp.c) and lazy rows (the
    default), with every row built, with the Python repair loop (which gets every row), and
    with no compiled piece (numpy)."""
    if path == "numpy":
        monkeypatch.setattr(native, "load_kernel", lambda name: None)
    elif not native.kernel_path("condense").exists() or not native.kernel_path("agentqp").exists():
        pytest.skip("the kernels are not built (make build-native builds them, a few seconds)")
    if path == "python-loop":
        monkeypatch.setattr(sqp, "compiled_agent_qp", lambda n, rows: None)
    solves = _solves(name)
    assert len(solves) >= 5
    backend = CorridorSqp(SPEC, solves[0]["x0"].shape[0])
    assert backend.assembly.compiled is (path != "numpy")
    assert (backend._compiled_qp is None) is (path in ("python-loop", "numpy"))
    backend.lazy_rows = path != "dense-rows"
    rows = backend.assembly.rows
    lazy = [False]

    def noting(*args, **kwargs):  # type: ignore[no-untyped-def]
        answer = rows(*args, **kwargs)
        lazy[0] |= backend.assembly.normals is not None
        return answer

    backend.assembly.rows = noting  # type: ignore[method-assign]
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
    assert lazy[0] is (path == "compiled")

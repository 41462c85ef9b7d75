"""Record solves of ``sqp-corridor`` from closed-loop runs of shipped scenario files.

The recordings pin the solver's answers: ``test_nmpc_recorded.py`` replays them and checks
that a faster implementation still returns the same plans. Regenerate them (from the
repository root) only when the solver's mathematics changes on purpose::

    .venv/bin/python tests/nmpc/record_sqp_problems.py

Each kept solve stores what :meth:`CorridorSqp.solve` reads (start state, references, last
input, guess inputs, trust-region factors) and what it returned (inputs, status, iterations,
trust factors after). The kept solves are the busiest ones of each run,
(most QPs: repairs, second iterations, halved steps), plus a few ordinary ones.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from cnmpc_fleet.spec.model import NmpcSpec
from cnmpc_node import sqp
from cnmpc_node.bench_solver import cold_start
from cnmpc_node.closed_loop import simulate
from cnmpc_node.scenario_file import load
from cnmpc_node.sqp import CorridorSqp

ROOT = Path(__file__).resolve().parents[2]
OUT = Path(__file__).with_name("data") / "sqp_recorded.npz"
FILES = ("circle-swap-7", "dense-grid-7", "stacked-swap-7", "opposing-flows-7", "dense-grid-10")
BUSIEST = 5
ORDINARY = 2
SPEC = dataclasses.replace(NmpcSpec(horizon=20), time_budget=2.0)


def _record(name: str) -> list[dict[str, Any]]:
    """Run one file in lockstep and return every solve's arguments and answer."""
    scenario = load(ROOT / "cnmpc_node" / "scenarios" / f"{name}.yaml", SPEC.r_safe).scenario
    calls: list[dict[str, Any]] = []
    original = CorridorSqp.solve
    original_qp = CorridorSqp._dense_qp
    qps = [0]

    def counting(self: CorridorSqp, *args):  # type: ignore[no-untyped-def]
        qps[0] += 1
        return original_qp(self, *args)

    def recording(self: CorridorSqp, x0, refs, u_prev, guess, deadline):  # type: ignore[no-untyped-def]
        trust = self.trust_scale.copy()
        qps[0] = 0
        result = original(self, x0, refs, u_prev, guess, float("inf"))
        assert result.plan is not None, f"{name}: a recorded solve must return a plan"
        calls.append(
            {
                "x0": x0.copy(),
                "refs": refs.copy(),
                "u_prev": u_prev.copy(),
                "guess": guess.inputs.copy(),
                "trust": trust,
                "inputs": result.plan.inputs.copy(),
                "iterations": result.iterations,
                "status": result.status,
                "trust_after": self.trust_scale.copy(),
                "qps": qps[0],
            }
        )
        return result

    CorridorSqp.solve = recording  # type: ignore[method-assign]
    CorridorSqp._dense_qp = counting  # type: ignore[method-assign]
    try:
        _, plan = cold_start(dataclasses.replace(SPEC, time_budget=30.0), scenario, "sqp-corridor")
        calls.clear()
        simulate(
            SPEC,
            scenario,
            600,
            "sqp-corridor",
            plant_rate=100,
            reach_tolerance=0.2,
            handover=plan,
            stop_after_arrival=2.0,
        )
    finally:
        CorridorSqp.solve = original  # type: ignore[method-assign]
        CorridorSqp._dense_qp = original_qp  # type: ignore[method-assign]
    return calls


def main() -> None:
    # Each QP call is counted in the Python loop (_dense_qp); agentqp.c runs the same loop
    # with the same answers (test_nmpc_recorded replays on both).
    sqp.compiled_agent_qp = lambda n, rows: None  # type: ignore[assignment]
    arrays: dict[str, np.ndarray] = {}
    for name in FILES:
        calls = _record(name)
        order = sorted(range(len(calls)), key=lambda i: (-calls[i]["qps"], i))
        rest = [i for i in range(len(calls)) if i not in order[:BUSIEST]]
        kept = sorted(order[:BUSIEST] + rest[:: max(1, len(rest) // ORDINARY)][:ORDINARY])
        for j, i in enumerate(kept):
            for key, value in calls[i].items():
                arrays[f"{name}/{j}/{key}"] = np.asarray(value)
        print(name, "kept", kept, "QPs", [calls[i]["qps"] for i in kept])
    OUT.parent.mkdir(exist_ok=True)
    np.savez_compressed(OUT, **arrays)
    print("wrote", OUT, OUT.stat().st_size, "bytes")


if __name__ == "__main__":
    main()

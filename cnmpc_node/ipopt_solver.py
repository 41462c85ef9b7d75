"""IPOPT backends: the joint multiple-shooting NLP of :mod:`cnmpc_node.ocp` through nlpsol.

``ipopt`` is the second reference: IPOPT's defaults (exact Hessian, MUMPS), warm-started from
the shifted plan (primal values only) on the exact pairwise constraint of Eq. 7.
``ipopt-tuned`` adds the options the notes measured to help: a looser optimality tolerance
with a tight constraint tolerance and MUMPS scaling off. ``ipopt-warm`` (the benchmark's
headline baseline) is ``ipopt-tuned`` warm-started in the primal and the dual: the previous
solution's ``lam_g``/``lam_x`` are passed back with ``warm_start_init_point``, and a plain
(cold-dual) solver is used while there are none yet (first solve, after a failure).
"""

from __future__ import annotations

import time
from typing import Any

import casadi as ca
import numpy as np

from cnmpc_fleet.spec.model import NmpcSpec
from cnmpc_node.model import FloatArray
from cnmpc_node.ocp import build_ocp
from cnmpc_node.plan import BackendResult, Plan

TUNED_OPTIONS: dict[str, Any] = {
    "tol": 1e-3,
    "acceptable_tol": 1e-2,
    "acceptable_iter": 1,
    "constr_viol_tol": 1e-4,
    "mumps_permuting_scaling": 0,
    "mumps_scaling": 0,
    "fast_step_computation": "yes",
    "min_refinement_steps": 0,
    "max_soc": 0,
}
"""Options the notes measured to help: looser optimality, tight feasibility, MUMPS tweaks."""
WARM_OPTIONS: dict[str, Any] = {
    **TUNED_OPTIONS,
    "warm_start_init_point": "yes",
    "warm_start_bound_push": 1e-6,
    "warm_start_slack_bound_push": 1e-6,
    "warm_start_mult_bound_push": 1e-6,
    "mu_init": 1e-3,
}
"""``ipopt-tuned`` plus a primal-dual warm start: the start is kept close to the bounds and the
barrier starts small, as the previous solution is already near the optimum."""
_GOOD_STATUS = ("Solve_Succeeded", "Solved_To_Acceptable_Level")


class IpoptBackend:
    """One built IPOPT solver for (spec, agents, options)."""

    def __init__(
        self,
        spec: NmpcSpec,
        agents: int,
        options: dict[str, Any],
        cold_options: dict[str, Any] | None = None,
    ) -> None:
        """Build the solver; with ``cold_options`` also a second one for solves that have no
        multipliers to start from, and the first one is then warm-started in the dual."""
        self.ocp = build_ocp(spec, agents)
        self.layout = self.ocp.layout
        self._solver = self._build(spec, options)
        self._cold = self._build(spec, cold_options) if cold_options is not None else None
        self._multipliers: tuple[FloatArray, FloatArray] | None = None

    def _build(self, spec: NmpcSpec, options: dict[str, Any]) -> Any:
        ipopt = {
            "print_level": 0,
            "sb": "yes",
            "max_iter": spec.max_iterations,
            "max_wall_time": spec.time_budget,
            **options,
        }
        return ca.nlpsol(
            "cnmpc",
            "ipopt",
            self.ocp.nlp,
            {"ipopt": ipopt, "print_time": False, "error_on_fail": False},
        )

    def solve(
        self, x0: FloatArray, refs: FloatArray, u_prev: FloatArray, guess: Plan, deadline: float
    ) -> BackendResult:
        """Solve the NLP from ``guess``; IPOPT's own wall-time limit is the spec's budget.

        IPOPT reads options only when a solver is built (0.3-0.5 s), so the limit is fixed at
        ``time_budget``; the caller still checks the real deadline afterwards.
        """
        if deadline - time.perf_counter() <= 0.0:
            return BackendResult(None, 0, "deadline", False)
        args: dict[str, Any] = {
            "x0": self.layout.pack_w(guess.states, guess.inputs),
            "p": self.layout.pack_p(x0, u_prev, refs),
            "lbx": self.ocp.lbw,
            "ubx": self.ocp.ubw,
            "lbg": self.ocp.lbg,
            "ubg": self.ocp.ubg,
        }
        solver = self._solver
        if self._cold is not None:
            if self._multipliers is None:
                solver = self._cold
            else:
                args["lam_g0"], args["lam_x0"] = self._multipliers
        result = solver(**args)
        stats = solver.stats()
        status = str(stats.get("return_status", "unknown"))
        iterations = int(stats.get("iter_count", 0))
        if status not in _GOOD_STATUS:
            self._multipliers = None
            return BackendResult(None, iterations, status, False)
        if self._cold is not None:
            self._multipliers = (
                np.asarray(result["lam_g"]).ravel(),
                np.asarray(result["lam_x"]).ravel(),
            )
        states, inputs = self.layout.unpack_w(np.asarray(result["x"]).ravel(), x0)
        return BackendResult(Plan(states, inputs), iterations, status, True)

    def forget(self) -> None:
        """Drop the multipliers (after a fallback or a cold start): the next solve is cold.

        ``ipopt`` and ``ipopt-tuned`` keep nothing between solves anyway: their warm start
        is the primal guess alone.
        """
        self._multipliers = None

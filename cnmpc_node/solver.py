"""The CNMPC solver: pick a backend by name, solve within the deadline, fall back safely.

Backends are built once per (spec, agents, solver name) and cached, since building one
costs from tens of milliseconds (SQP) to half a second (IPOPT). Every solve either returns a
plan the backend vouched for within ``time_budget`` or the safe fallback, flagged: the
shifted previous plan, or hover thrust with level attitude when there is none. Whatever
happens, the inputs returned are finite and inside the input bounds.

Solvers (``NmpcSpec.solver``):

* ``ipopt``: second reference. Exact pairwise constraints (Eq. 7 plus a chord condition), IPOPT
  defaults with exact Hessian and MUMPS, warm-started from the shifted plan.
* ``ipopt-tuned``: the same problem with the IPOPT options the notes measured to help.
* ``ipopt-warm`` (benchmark only, the headline baseline): ``ipopt-tuned`` warm-started in the
  primal and the dual.
* ``panoc`` (benchmark only): the paper's PANOC through Optimization Engine, penalty method.
* ``sqp-corridor`` (default): per-agent corridors, Gauss-Newton SQP with one dense DAQP QP
  per agent and a safety check on the exact rollout (:mod:`cnmpc_node.sqp`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import Protocol

import numpy as np

from cnmpc_fleet.spec.model import NmpcSpec
from cnmpc_node.ipopt_solver import TUNED_OPTIONS, WARM_OPTIONS, IpoptBackend
from cnmpc_node.model import NU, NX, FloatArray, ModelParameters, NumericModel, hover_input
from cnmpc_node.ocp import input_bounds
from cnmpc_node.plan import (
    BackendResult,
    Plan,
    brake_plan,
    hover_guess,
    line_guess,
    rollout_plan,
    shifted_plan,
)
from cnmpc_node.separation import (
    between_sample_margin,
    pair_indices,
    required_clearance,
    stagewise_clearance,
)
from cnmpc_node.sqp import CorridorSqp

SOLVER_NAMES = ("ipopt", "ipopt-tuned", "sqp-corridor")
DEFAULT_SOLVER = "sqp-corridor"
BASELINE_SOLVERS = ("ipopt-warm", "panoc")
"""Solvers for ``fleet bench solver`` only, not for a Fleet: ``ipopt-warm`` (IPOPT tuned and
warm-started in the primal and dual, the headline baseline) and ``panoc`` (the paper's
solver through Optimization Engine, built by the benchmark, :mod:`cnmpc_node.panoc`)."""
COLD_STARTS = ("hover", "line")
LINE_GUESS_SPEED = 1.0
"""Speed [m/s] of the straight-line cold-start guess."""


class Backend(Protocol):
    """An optimisation method behind :class:`NmpcSolver`."""

    def solve(
        self, x0: FloatArray, refs: FloatArray, u_prev: FloatArray, guess: Plan, deadline: float
    ) -> BackendResult: ...

    def forget(self) -> None: ...


@dataclass(frozen=True)
class Solution:
    """The result of one solve.

    ``plan`` holds the predicted states (N+1, agents, 8) and ``inputs`` (N, agents, 3);
    ``inputs[0]`` is the command to send. ``fallback`` is True when the solver's answer was
    replaced by the safe fallback (then ``success`` is False and ``status`` says why).
    """

    plan: FloatArray
    inputs: FloatArray
    success: bool
    iterations: int
    solve_time: float
    status: str
    fallback: bool = False
    cpu_time: float = 0.0
    """CPU seconds the solving thread spent on the solve (``solve_time`` is wall time: it
    also counts the time the thread waited for a core)."""

    @property
    def command(self) -> FloatArray:
        """Return the inputs to apply now, one row (roll, pitch, thrust) per agent."""
        return np.asarray(self.inputs[0], dtype=float)

    def as_plan(self) -> Plan:
        return Plan(self.plan, self.inputs)


def build_backend(spec: NmpcSpec, agents: int, solver: str) -> Backend:
    """Build the backend ``solver`` for ``agents`` agents (uncached; see :func:`backend_for`)."""
    if solver == "ipopt":
        return IpoptBackend(spec, agents, {})
    if solver == "ipopt-tuned":
        return IpoptBackend(spec, agents, TUNED_OPTIONS)
    if solver == "sqp-corridor":
        return CorridorSqp(spec, agents)
    if solver == "ipopt-warm":
        return IpoptBackend(spec, agents, WARM_OPTIONS, cold_options=TUNED_OPTIONS)
    if solver == "panoc":
        from cnmpc_node.panoc import PanocBackend

        return PanocBackend(spec, agents)
    known = ", ".join(SOLVER_NAMES + BASELINE_SOLVERS)
    raise ValueError(f"unknown solver {solver!r}; choose one of {known}")


_BACKENDS: dict[tuple[NmpcSpec, int, str], Backend] = {}


def backend_for(spec: NmpcSpec, agents: int, solver: str) -> Backend:
    """Return the cached backend for (spec, agents, solver), building it on first use."""
    key = (spec, agents, solver)
    if key not in _BACKENDS:
        _BACKENDS[key] = build_backend(spec, agents, solver)
    return _BACKENDS[key]


class NmpcSolver:
    """Solve the CNMPC of a fixed set of agents step after step, warm-starting itself."""

    def __init__(
        self,
        spec: NmpcSpec,
        agents: int,
        solver: str | None = None,
        cold_start: str = "hover",
        backend: Backend | None = None,
    ) -> None:
        """``backend`` is a built backend of ``solver`` for (spec, agents) to use instead of
        the process's cached one (:func:`backend_for`), for a second solver of the same size
        that must not share the first one's state (a migration's new controller in a
        benchmark)."""
        if cold_start not in COLD_STARTS:
            raise ValueError(f"cold_start must be one of {COLD_STARTS}, not {cold_start!r}")
        self.spec = spec
        self.agents = agents
        self.name = solver or spec.solver
        self.cold_start = cold_start
        self.model = NumericModel(ModelParameters.from_spec(spec), spec.sampling_time)
        self.backend = backend if backend is not None else backend_for(spec, agents, self.name)
        self.u_lower, self.u_upper = input_bounds(spec)
        self.last: Solution | None = None
        self.pairs = pair_indices(agents)
        self.radius = spec.r_safe + between_sample_margin(spec)
        self.time_budget: float | None = spec.time_budget
        """Wall seconds a solve may take before its answer is replaced by the fallback; None
        for no wall-clock budget (a stepped clock: every solve runs to convergence or the
        backend's iteration cap, so the answer does not depend on the machine's speed)."""

    def warm_up(self) -> None:
        """Run one throw-away solve so that the first real one pays no first-call costs.

        Agents hover 2 m apart on a line and are asked to move 0.5 m; every lazily built
        piece (mapped functions, QP solvers, IPOPT's first factorisation) gets built here,
        before the controller is handed its agents.
        """
        x0 = np.zeros((self.agents, NX))
        x0[:, 0] = 2.0 * np.arange(self.agents)
        x0[:, 2] = 1.0
        refs = x0.copy()
        refs[:, 1] += 0.5
        hover = np.tile(hover_input(self.model.params), (self.agents, 1))
        self.solve(x0, refs, hover)
        self.reset()

    def reset(self) -> None:
        """Forget the previous plan so the next solve starts cold."""
        self.last = None
        self.backend.forget()

    def solve(
        self,
        x0: FloatArray,
        refs: FloatArray,
        u_prev: FloatArray,
        warm_start: Plan | None = None,
    ) -> Solution:
        """Solve from the (delay-predicted) state ``x0`` (agents, 8) towards ``refs``.

        ``refs`` is (agents, 8) for a set point or (N, agents, 8) for stages 1..N; ``u_prev``
        (agents, 3) is the input last applied. ``warm_start`` (the plan the agents fly or
        one handed over by another controller, already aligned to ``x0``) overrides the
        shifted previous solution and is the fallback's first candidate; with neither, the
        solve starts from the cold-start guess.
        """
        start = time.perf_counter()
        cpu_start = time.thread_time()
        budget = self.time_budget
        deadline = math.inf if budget is None else start + budget
        refs = self._stage_refs(refs)
        guess = warm_start if warm_start is not None else self._guess(x0, refs)
        if not (np.all(np.isfinite(guess.states)) and np.all(np.isfinite(guess.inputs))):
            guess = self._cold_guess(x0, refs)
        result = self.backend.solve(x0, refs, u_prev, guess, deadline)
        elapsed = time.perf_counter() - start
        in_time = budget is None or elapsed <= budget
        plan = result.plan if result.success and in_time else None
        status = result.status if in_time else "deadline"
        if plan is not None:
            solution = self._accept(plan, result, elapsed)
        else:
            self.backend.forget()
            solution = self.fallback(x0, status, result.iterations, start, warm_start)
        solution = replace(solution, cpu_time=time.thread_time() - cpu_start)
        self.last = solution
        return solution

    def fallback(
        self,
        x0: FloatArray,
        status: str,
        iterations: int,
        start: float,
        continuation: Plan | None = None,
    ) -> Solution:
        """Return a stopping plan that keeps every pair apart, flagged as a fallback.

        Candidates, in order: ``continuation`` (the rest of the plan the agents fly, aligned
        to ``x0``) or else the shifted previous plan (either ends at rest and was checked when
        it was made), then a braking plan from the current state (:func:`brake_plan`). The
        first whose rollout from ``x0`` keeps every pair's chords at the required 3D
        clearance (``R``, or recovering towards it) is sent; when none does, the one with
        the larger worst margin. Without a previous plan the braking plan is the first.
        """
        candidates: list[tuple[str, Plan]] = []
        if continuation is not None:
            candidates.append(("shifted", rollout_plan(self.model, x0, continuation.inputs)))
        elif self.last is not None:
            candidates.append(("shifted", shifted_plan(self.model, self.last.as_plan(), x0)))
        brake = self.brake_from(x0)
        candidates.append(("brake" if candidates else "hover", brake))
        reason, plan = max(candidates, key=lambda c: self.worst_margin(c[1]) >= 0.0)
        if self.worst_margin(plan) < 0.0:
            reason, plan = max(candidates, key=lambda c: self.worst_margin(c[1]))
        inputs = self._safe_inputs(plan.inputs)
        states = np.where(np.isfinite(plan.states), plan.states, x0[None])
        return Solution(
            states,
            inputs,
            False,
            iterations,
            time.perf_counter() - start,
            f"fallback:{reason}:{status}",
            fallback=True,
        )

    def brake_from(self, x0: FloatArray) -> Plan:
        """Return the braking plan (:func:`brake_plan`) of one horizon from ``x0``."""
        m = self.spec.model
        return brake_plan(
            self.model,
            x0,
            self.spec.horizon,
            self.u_lower,
            self.u_upper,
            m.roll_gain,
            m.pitch_gain,
        )

    def worst_margin(self, plan: Plan) -> float:
        """Return the smallest clearance minus the required one over the plan [m]."""
        if self.pairs[0].size == 0:
            return np.inf
        if not np.all(np.isfinite(plan.states)):
            return -np.inf
        need = required_clearance(plan.states, self.pairs, self.radius, self.spec.sampling_time)
        return float(np.min(stagewise_clearance(plan.states, self.pairs) - need))

    def _accept(self, plan: Plan, result: BackendResult, elapsed: float) -> Solution:
        inputs = self._safe_inputs(plan.inputs)
        return Solution(plan.states, inputs, True, result.iterations, elapsed, result.status)

    def _guess(self, x0: FloatArray, refs: FloatArray) -> Plan:
        if self.last is not None:
            return shifted_plan(self.model, self.last.as_plan(), x0)
        return self._cold_guess(x0, refs)

    def _cold_guess(self, x0: FloatArray, refs: FloatArray) -> Plan:
        if self.cold_start == "line":
            return line_guess(
                x0, refs[-1, :, :3], self.spec.horizon, self.spec.sampling_time, LINE_GUESS_SPEED
            )
        return hover_guess(self.model, x0, self.spec.horizon)

    def _stage_refs(self, refs: FloatArray) -> FloatArray:
        """Return references for stages 1..N, shape (N, agents, 8)."""
        N = self.spec.horizon
        refs = np.asarray(refs, dtype=float)
        if refs.shape == (self.agents, NX):
            return np.broadcast_to(refs, (N, self.agents, NX)).copy()
        if refs.shape == (N, self.agents, NX):
            return refs
        raise ValueError(f"refs must be ({self.agents}, {NX}) or ({N}, {self.agents}, {NX})")

    def _safe_inputs(self, inputs: FloatArray) -> FloatArray:
        """Clip inputs to the bounds and replace anything non-finite by hover."""
        hover = self.model.params.gravity
        clean = np.where(np.isfinite(inputs), inputs, 0.0)
        clean[..., 2] = np.where(np.isfinite(inputs[..., 2]), clean[..., 2], hover)
        return np.clip(clean, self.u_lower, self.u_upper).reshape(-1, self.agents, NU)

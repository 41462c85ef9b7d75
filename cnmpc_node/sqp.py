"""Sequential convex programming over per-agent safe corridors (the ``sqp-corridor`` solver).

Each iteration:

1. roll every agent's inputs through the exact model (single shooting) and take ``dX/dU``;
2. place one separating plane (any orientation, in 3D) per pair and sample interval and
   give each agent its own side, ``R/2`` from the middle
   (:func:`cnmpc_node.separation.split_planes`): the middle of the current plan, or, in the
   first iteration of a solve that starts a tight crowd from rest, the middle of where a
   small coupled QP over coarse moves predicts the pair (:mod:`cnmpc_node.coordinator`;
   the plan's middle pins such a crowd);
3. solve one small dense QP per agent with DAQP, a dual active-set solver that is fast on
   these: Gauss-Newton cost of Eq. 6, linearised corridor rows, input bounds, rest at the
   end of the horizon, and a per-agent trust region on the input change;
4. roll out the new inputs and keep them only if every pair of agents keeps ``R`` along
   every chord between samples, else halve the step.

Why it is fast: the corridors imply the pairwise constraint, so the coupled problem splits
into one QP per agent, and the total cost grows linearly with the agents instead of with
the square of the pairs. Why it is safe: what it returns is always the checked rollout of
the exact model. Why it does not get stuck: the planes come from the current plan, which
keeps them, so each QP is feasible from where it starts (rows the start already violates
share a slack so the QP never fails); the plan ends at rest, so the shifted plan with hover
appended is again safe at the next step (recursive feasibility, and a safe fallback).
Over iterations and control steps the planes follow the plan: the convex-concave procedure
on Eq. 7.
"""

from __future__ import annotations

import time

import numpy as np

from cnmpc_fleet.spec.model import NmpcSpec
from cnmpc_node.agent_qp import AgentQpBatch, compiled_agent_qp
from cnmpc_node.assembly import AgentQps, QpAssembly
from cnmpc_node.condensed import (
    CostMatrices,
    DenseQp,
    Rollout,
)
from cnmpc_node.coordinator import Coordinator
from cnmpc_node.model import NU, NX, FloatArray, ModelParameters, NumericModel
from cnmpc_node.ocp import input_bounds
from cnmpc_node.plan import BackendResult, Plan
from cnmpc_node.separation import (
    TIE_BREAK_ANGLE,
    all_pair_slots,
    between_sample_margin,
    pair_indices,
    relative_positions,
    required_clearance,
    split_at,
    stagewise_clearance,
)

PLAN_BAND = 0.02
"""Extra clearance [m] the corridors ask for beyond what acceptance needs, so that the
model mismatch and linearisation error of one step do not turn a plan that was just safe
into an unsafe start for the next solve."""
SAFETY_TOLERANCE = 1e-6
"""Clearance [m] below the radius still accepted: a corridor row that is exactly tight
leaves second-order rounding of this size in the rollout."""
TERMINAL_TOLERANCE = 1e-3
"""Largest speed [m/s] and roll or pitch [rad] at the end of a plan (terminal rest)."""
ROW_BUFFER = 0.01
"""Tightening [m] of the QP's corridor rows against the rollout's linearisation error."""
ACTIVE_SLACK = 0.2
"""Corridor rows with more slack [m] than this start outside the QP; they are added back and
the QP is solved again whenever its solution would violate them, so none is ever dropped."""
LAZY_ROWS = True
"""Build an agent QP's corridor rows only when its QP takes them (first, or in a repair) and
check the others from the agent's position changes, in the compiled repair loop
(``cnmpc_rows_lazy`` in ``condense.c`` writes the normals instead of dense rows,
``cnmpc_agent_qp_lazy`` in ``agentqp.c`` builds the rows straight into the QP). The same rows
from the same products, so the same QPs: in lockstep on all 24 shipped files the plans were
identical to the bit. Only with the compiled loop: the Python loop reads every row, so it
gets them all."""
SOFT_PENALTY = (1e6, 1e4)
"""Linear [1/m] and quadratic [1/m^2] cost of the QP's one slack on the rows its start point
already violates: the QP is never infeasible, and an iterate that needed the slack fails
the safety check instead, so the slack only ever buys a best effort towards safety."""
TRUST_REGION = np.array([0.4, 0.4, 8.0])
"""Largest change of (roll, pitch [rad], thrust [m/s^2]) one QP may make to any input. Each
agent's region is scaled by its own factor, halved when the rollout's cost disagrees with
the QP's prediction by more than half the predicted change and doubled (up to 1) when they
agree: the linearisation is only good near the plan, and with a fixed large region long
horizons swung between full and least thrust from one step to the next, while a fixed small
one slowed crowded crossings until they jammed."""
TRUST_LIMITS = (1 / 16, 1.0)
"""Smallest and largest trust-region factor."""
STEP_FRACTIONS = (1.0, 0.5, 0.25)
"""Fractions of the QP step tried, longest first, until the rollout is safe."""
MIN_ITERATIONS = 2
"""Iterations a solve makes unless the first already converged (then more only when an
iterate fails the safety check). From the second on, only the agents whose inputs the first
moved by at least :data:`REFINE_ABOVE` (over :data:`REFINE_STAGES`) are solved again.
Measured on the shipped 7-agent files (lockstep, N = 20): with 1 (a real-time iteration)
the agents arrived in 2.6-3.7 s, 1.08-1.36x ipopt-warm's time; with 2 in 2.5-2.9 s
(opposing flows 4.1 s, where ipopt-warm does not arrive), within 1.25x everywhere; 3-4 or
iterating to convergence gained at most 0.2-0.5 s more at several times the p95. All 10-
and 14-agent files arrived with 2. Iterating dense-grid-10 to convergence at every step
(issue 12, fourth session) arrived in 5.5 s against 3.4 s."""
REFINE_ABOVE = 0.2
"""Largest change of an agent's inputs (rad of roll or pitch, m/s^2 of thrust, over the
first :data:`REFINE_STAGES` stages of its plan) in the first iteration below which that
agent's QP is not solved again. Measured earlier over the whole plan at 0.3, on the shipped
7-agent files against re-solving every agent (lockstep, N = 20, CPU time): the same arrival
times, the second iteration on 30-40 % of the solves instead of 90-100 %, and half the CPU
time per run; 0.5 and more let dense grids arrive 0.1 s later. Over the first five stages,
0.2 arrived sooner than 0.3 on close-goals and layered-swap-10."""
REFINE_STAGES = 5
"""Stages at the start of an agent's plan whose input change decides whether the agent is
solved again (:data:`REFINE_ABOVE`): the plan's start is what flies before the next solve,
which goes on from the rest of the plan anyway. Measured on the 24 shipped files (lockstep,
N = 20, against the whole plan and 0.3): mean iterations per solve 1.23 against 1.35, CPU
p95 lower on 21 of 24 files (nice 19, two runs at a time), arrivals the same or sooner on
19 and 0.1-0.3 s later on 5, within 1.25x ipopt-warm's on every comparable file but
dense-grid-10 (1.33 against 1.42); over five 2 mm jitters of the starts dense-grid-10
arrived in 3.0-3.3 s against 3.0-4.6 s and close-goals-7 in 2.8-2.9 s against 3.0-3.1 s.
Three stages at 0.15 (dense-grid-10 1.50) and ten at 0.3 (random-planar-10 1.38) did
worse."""
REFINE_ROUNDING = 1e-9
"""Below :data:`REFINE_ABOVE` by at most this, a change still counts as reaching it. A step
at a halved trust bound (0.5 x 0.4 rad) is exactly :data:`REFINE_ABOVE`, and ``(U + 0.2) - U``
rounds to either side of 0.2: without this the rounding of a DAQP build (FMA or not, issue 12
fifth session) decided whether the agent was solved again, and the plan changed by 0.2."""
STEP_TOLERANCE = 1e-3
"""Largest input change below which the iteration has converged."""
SOFT_BELOW = 1e-9
"""Slack [m, or m/s and rad for the terminal rows] below which a row counts as violated at
the start point and shares the QP's slack. Rows kept exactly, within rounding (terminal rest
rows are linear in the inputs, so a step leaves them exactly tight), stay hard: with a zero
threshold, a rounding error of 1e-17 decided whether such a row was loosened by the slack
of the rows that really were violated, and the step changed by up to 0.25."""
COORDINATE = True
"""Split tight pairs of a crowd at rest where :class:`cnmpc_node.coordinator.Coordinator`
predicts their middles, in the first iteration of the solves it is due in, instead of at
the middles of the current plan. Measured in lockstep, N = 20 (issue 12, arrival session):
dense-grid-10 arrived in 2.7 s against 3.2 s (ipopt-warm 2.4 s), dense-grid-7 in 2.6 s
against 2.8 s and dense-grid-14 in 3.1 s against 4.7 s; over five 2 mm jitters of the
starts 2.6-2.8 s against 3.0-3.3 s, 2.6-2.7 against 2.7-2.9 and 2.9-4.3 against 3.2-11.1.
It ran in the first two solves of each of those runs and in none of the other 21 shipped
files, whose runs were the same to the bit."""
_MAX_REPAIRS = 4


class CorridorSqp:
    """The built SQP solver of one (agents, horizon): rollout function, cost and QP solvers."""

    def __init__(self, spec: NmpcSpec, agents: int, min_iterations: int = MIN_ITERATIONS) -> None:
        params = ModelParameters.from_spec(spec)
        self.N = spec.horizon
        self.dt = spec.sampling_time
        self.agents = agents
        self.rollout = Rollout(params, spec.sampling_time, self.N)
        self.model = NumericModel(params, spec.sampling_time)
        self.cost = CostMatrices.from_spec(spec)
        self.assembly = QpAssembly(self.rollout, self.cost)
        self.pairs = pair_indices(agents)
        self.slots = all_pair_slots(agents)
        self.radius = spec.r_safe + between_sample_margin(spec)
        lower, upper = input_bounds(spec)
        self.u_lower = np.tile(lower, self.N)
        self.u_upper = np.tile(upper, self.N)
        self.max_iterations = spec.max_iterations
        self.trust = np.tile(TRUST_REGION, self.N)
        self.trust_scale = np.ones(agents)
        self.min_iterations = min_iterations
        self.refine_above = REFINE_ABOVE
        self.refine_stages = REFINE_STAGES
        most_rows = 2 * self.N * max(agents - 1, 1) + 10
        self._qp = DenseQp(NU * self.N, most_rows, SOFT_PENALTY)
        self._compiled_qp = compiled_agent_qp(NU * self.N, most_rows)
        """The agent QPs' loop in C (``agentqp.c``), or None: the Python loop runs."""
        self._every = np.arange(agents)
        """The ids of every agent, one array for all iterations that solve them all (the
        kernels keep its address)."""
        self.coordinator = Coordinator(self.N, agents, self.pairs, SOFT_PENALTY)
        self.coordinate = COORDINATE
        self.lazy_rows = LAZY_ROWS
        """Build only the rows each agent QP takes (:data:`LAZY_ROWS`); it takes effect only
        while the compiled loop runs the agent QPs."""
        for movers in range(1, agents + 1):
            self.assembly.prepare(movers)
        self.model.rollout(np.zeros((agents, NX)), np.zeros((self.N, agents, NU)))

    def forget(self) -> None:
        """Reset the trust regions (after a fallback or a cold start)."""
        self.trust_scale[:] = 1.0

    def solve(
        self,
        x0: FloatArray,
        refs: FloatArray,
        u_prev: FloatArray,
        guess: Plan,
        deadline: float,
    ) -> BackendResult:
        """Iterate from the guess's inputs until accepted, converged, capped or out of time.

        With ``min_iterations`` 1 this is a real-time iteration: one QP per agent, and more
        only when the result fails the safety check. A step whose rollout is unsafe is
        halved (the rollout is cheap), so from a safe start the iterates never leave the
        safe set, and a safe start is itself an answer ("kept") if no step can be taken in
        time. When no fraction is safe the next QP drops the tie-break turn, whose planes
        the start point keeps, and after that it goes on from the unsafe iterate, as
        repeating the same QP would give the same answer.
        """
        d_goal = relative_positions(refs[-1:], self.pairs)[0]
        inputs = np.clip(guess.inputs, self.u_lower[:NU], self.u_upper[:NU])
        states = self.model.rollout(x0, inputs)
        radius = self._radius(states)
        corridor_radius = radius + PLAN_BAND
        best = Plan(states, inputs) if self.is_safe(states, radius) else None
        status = "kept"
        tie_break = TIE_BREAK_ANGLE
        iterations = 0
        last_duration = 0.0
        movers = np.ones(self.agents, dtype=bool)
        coordinate = self.coordinate and self.coordinator.due(x0, refs[-1, :, :3], self.radius)
        for iterations in range(1, self.max_iterations + 1):
            started = time.perf_counter()
            if started + last_duration >= deadline:
                status = "deadline" if best is None else status
                break
            ids = np.flatnonzero(movers)
            if ids.size == self.agents:  # every agent: the arrays themselves, no copies
                ids = self._every
                qps = self.assembly(x0, inputs, states, refs, u_prev)
            else:
                own = (x0[ids], inputs[:, ids], states[:, ids], refs[:, ids], u_prev[ids])
                qps = self.assembly(*own)
            stepped = self._step(
                x0,
                refs,
                u_prev,
                inputs,
                states,
                qps,
                d_goal,
                corridor_radius,
                tie_break,
                deadline,
                ids,
                coordinate,
            )
            coordinate = False
            if stepped is None:
                status = "deadline" if best is None else status
                break
            target, target_states, solved = stepped
            step = self._safe_step(x0, inputs, target, target_states, radius)
            last_duration = time.perf_counter() - started
            if step is None:
                if tie_break == 0.0:
                    inputs, states = target, target_states
                tie_break = 0.0
                movers[:] = True
                continue
            if not solved:
                tie_break = 0.0
            delta = np.abs(step.inputs - inputs)
            change = float(np.max(delta))
            inputs, states, best = step.inputs, step.states, step
            status = "converged" if change < STEP_TOLERANCE else "accepted"
            if change < STEP_TOLERANCE or iterations >= self.min_iterations:
                break
            movers = self.refined(delta)
            if not np.any(movers):
                break
        if best is None:
            return BackendResult(None, iterations, f"unsafe:{status}", False)
        return BackendResult(best, iterations, status, True)

    def refined(self, delta: FloatArray) -> np.ndarray:
        """Return which agents the next iteration solves again, from the input change
        ``delta`` (N, agents, 3) of this one (:data:`REFINE_ABOVE`, :data:`REFINE_STAGES`)."""
        moved = np.max(delta[: self.refine_stages], axis=(0, 2))
        return np.asarray(moved >= max(self.refine_above, STEP_TOLERANCE) - REFINE_ROUNDING)

    def _safe_step(
        self,
        x0: FloatArray,
        inputs: FloatArray,
        target: FloatArray,
        target_states: FloatArray,
        radius: FloatArray,
    ) -> Plan | None:
        """Return the longest of the full, half and quarter steps whose rollout is safe.

        ``target_states`` is the rollout of the full step (``target``), already made for
        the trust-region test.
        """
        for fraction in STEP_FRACTIONS:
            if fraction == 1.0:
                candidate, states = target, target_states
            else:
                candidate = inputs + fraction * (target - inputs)
                states = self.model.rollout(x0, candidate)
            if self.is_safe(states, radius):
                return Plan(states, candidate)
        return None

    def is_safe(self, states: FloatArray, radius: FloatArray) -> bool:
        """Check every pair's chords between samples against the (recovery) radius."""
        compiled = self.assembly.is_safe(states, self.pairs, radius, SAFETY_TOLERANCE)
        if compiled is not None:
            return compiled
        if not np.all(np.isfinite(states)):
            return False
        clearance = stagewise_clearance(states, self.pairs)
        return bool(np.all(clearance >= radius - SAFETY_TOLERANCE))

    def _radius(self, states: FloatArray) -> FloatArray:
        """Return the required clearance per interval and pair (intervals, pairs), in 3D
        (:func:`cnmpc_node.separation.required_clearance`)."""
        return required_clearance(states, self.pairs, self.radius, self.dt)

    def _step(
        self,
        x0: FloatArray,
        refs: FloatArray,
        u_prev: FloatArray,
        inputs: FloatArray,
        states: FloatArray,
        qps: AgentQps,
        d_goal: FloatArray,
        radius: FloatArray,
        tie_break: float,
        deadline: float = float("inf"),
        ids: np.ndarray | None = None,
        coordinate: bool = False,
    ) -> tuple[FloatArray, FloatArray, bool] | None:
        """Solve the corridor QP of the agents ``ids`` (every agent when None) once; agents
        whose QP fails or who are not solved keep their inputs.

        ``states`` is the rollout of ``inputs`` and ``qps`` the linearisation of the agents
        ``ids`` only (:class:`cnmpc_node.assembly.QpAssembly`, which also builds the planes
        and rows). Returns the inputs, their rollout and whether every QP was solved, or None
        when the deadline passed between two agents' QPs (a starved process overruns by one
        QP, not one iteration). The safety check on the combined rollout decides what
        may be kept: an agent whose QP failed flies its previous plan, which is what the
        fallback would make it do. Everything but the QP calls themselves is batched over
        the agents, and only the agents solved are linearised.
        """
        ids = self._every if ids is None else ids
        every = ids is self._every
        own_states = states if every else states[:, ids]
        H, g = qps.H, qps.g
        movers, n = g.shape
        bounds = self.assembly.bounds(
            ids, inputs, self.trust, self.trust_scale, self.u_lower, self.u_upper
        )
        if bounds is None:
            U = inputs[:, ids].transpose(1, 0, 2).reshape(movers, n)
            trust = self.trust[None, :] * self.trust_scale[ids, None]
            lbx = np.maximum(self.u_lower[None, :] - U, -trust)
            ubx = np.maximum(np.minimum(self.u_upper[None, :] - U, trust), lbx)
        else:
            U, lbx, ubx = bounds
        planes = self.assembly.planes(states, self.pairs, d_goal, radius, tie_break)
        if coordinate and movers == self.agents:
            middle = self.coordinator.middles(
                states,
                qps,
                planes,
                radius,
                lbx,
                ubx,
                ROW_BUFFER,
                TERMINAL_TOLERANCE,
                SOFT_BELOW,
            )
            if middle is not None:
                planes = split_at(planes, middle)
        A, lba, slack, real = self.assembly.rows(
            planes,
            self.pairs,
            self.slots if every else self.slots[ids],
            radius,
            ids,
            own_states,
            qps,
            ROW_BUFFER,
            TERMINAL_TOLERANCE,
            self.lazy_rows and self._compiled_qp is not None,
        )
        normals = self.assembly.normals
        masks = self.assembly.masks(slack, real, SOFT_BELOW, ACTIVE_SLACK)
        if masks is None:
            masks = (slack < -SOFT_BELOW).astype(float), real & (slack < ACTIVE_SLACK)
        soft, first = masks
        du_all = np.zeros((movers, n))
        positions = None if normals is None else qps.positions
        batch = AgentQpBatch(H, g, A, soft, lba, real, first, lbx, ubx, positions, normals)
        solved = True
        for j in range(movers):
            if time.perf_counter() > deadline:
                return None
            answer = self._agent_qp(batch, j)
            if answer is None:
                solved = False
                continue
            du_all[j] = answer
        predicted = np.zeros(self.agents)
        predicted[ids] = np.einsum("ai,ai->a", du_all, g + 0.5 * (H @ du_all[..., None])[..., 0])
        new_inputs = self.assembly.step_inputs(ids, inputs, U, du_all)
        if new_inputs is None:
            new_inputs = inputs.copy()
            new_inputs[:, ids] = (U + du_all).reshape(movers, self.N, NU).transpose(1, 0, 2)
        new_states = self.model.rollout(x0, new_inputs)
        self._adapt_trust(states, inputs, new_states, new_inputs, refs, u_prev, predicted)
        return new_inputs, new_states, solved

    def _adapt_trust(
        self,
        states: FloatArray,
        inputs: FloatArray,
        new_states: FloatArray,
        new_inputs: FloatArray,
        refs: FloatArray,
        u_prev: FloatArray,
        predicted: FloatArray,
    ) -> None:
        """Shrink the trust region of agents whose rollout disagrees with the QP's model.

        An agent not solved again (or whose QP failed) predicted no change and got none, so
        its region grows, as it did when its own small step agreed with its model.
        """
        args = (states, inputs, new_states, new_inputs, refs, u_prev, predicted)
        compiled = self.assembly.adapt_trust(*args, self.trust_scale, TRUST_LIMITS)
        if compiled is not None:
            self.trust_scale = compiled
            return
        before = self.assembly.costs(states, inputs, refs, u_prev)
        after = self.assembly.costs(new_states, new_inputs, refs, u_prev)
        change = np.abs(predicted) + 1e-6 * (1.0 + before)
        mismatch = np.abs(after - before - predicted)
        factor = np.where(mismatch > 0.5 * change, 0.5, np.where(mismatch < 0.1 * change, 2.0, 1.0))
        self.trust_scale = np.minimum(
            np.maximum(self.trust_scale * factor, TRUST_LIMITS[0]), TRUST_LIMITS[1]
        )

    def _agent_qp(self, batch: AgentQpBatch, j: int) -> FloatArray | None:
        """Solve one agent's QP, adding back any left-out row its solution would violate.

        The rows marked ``soft`` (violated at the start point) share one slack variable
        (:data:`SOFT_PENALTY`), so the QP stays feasible. ``active`` is the first guess of
        the rows that matter. After ``_MAX_REPAIRS`` rounds every row goes in, so leaving
        rows out never changes the answer, only the time to reach it. A repair is the same
        QP with more rows: it keeps the cost and bounds already written and starts DAQP from
        the working set of the solve before (:meth:`cnmpc_node.condensed.DenseQp.resolve`).
        The QP is agent ``j``'s of ``batch``. ``agentqp.c`` runs this loop when it was built
        (:mod:`cnmpc_node.agent_qp`), with the same answers.
        """
        if self._compiled_qp is not None:
            return self._compiled_qp.solve(batch, j, SOFT_PENALTY, _MAX_REPAIRS)
        if batch.normals is not None:
            raise ValueError("a batch of lazy rows needs the compiled loop (agentqp.c)")
        H, g, A, soft, lba = batch.H[j], batch.g[j], batch.A[j], batch.soft[j], batch.lba[j]
        real, active, lbx, ubx = batch.real[j], batch.active[j], batch.lbx[j], batch.ubx[j]
        self._qp.start(H, g, lbx, ubx)
        inside = active.copy()
        self._qp.add_rows(A[active], lba[active], soft[active])
        for repair in range(_MAX_REPAIRS + 1):
            x = self._dense_qp()
            if x is None:
                return None
            du = np.clip(x, lbx, ubx)
            missed = real & ~inside & (A @ du < lba - 1e-9)
            if not np.any(missed):
                return du
            added = real & ~inside if repair == _MAX_REPAIRS - 1 else missed
            self._qp.add_rows(A[added], lba[added], soft[added])
            inside |= added
        return None

    def _dense_qp(self) -> FloatArray | None:
        """Solve the agent's QP with the rows it has so far (one DAQP call)."""
        return self._qp.resolve()

"""Each SQP iteration's per-agent work outside the QP solver, in compiled calls.

Each iteration needs, per agent solved, the condensed Gauss-Newton QP of Eq. 6 in the input
change ``dU`` and the sensitivities of the positions (corridor rows) and of the end state
(terminal rest rows); then the pair planes, every agent's corridor rows linearised, the safety
check of each candidate and the agents' costs for the trust regions. In numpy that is some
hundred small array operations per iteration (:func:`cnmpc_node.condensed.gauss_newton_qp`,
:func:`cnmpc_node.separation.split_planes`, ``corridor_rows``, ``linearised_rows``,
``agent_costs``): 1-1.5 ms at 7 agents, about two thirds of a two-iteration solve's time
outside DAQP. Around the QPs, ``sqp.CorridorSqp._step`` also needs their bounds in ``dU``,
which rows start in them and the next inputs, and ``_adapt_trust`` the trust regions' factors:
:meth:`QpAssembly.bounds`, :meth:`~QpAssembly.masks`, :meth:`~QpAssembly.step_inputs` and
:meth:`~QpAssembly.adapt_trust` do those by numpy's own operations (the same values, to the
bit), one call each instead of some thirty numpy operations per iteration.

``condense.c`` (built by ``make build-native``, :mod:`cnmpc_node.native`) does each piece in
one call for all agents. The QPs come from the compiled rollout's step Jacobians: ``G``
forward with the Jacobians' zeros skipped (never stored for more than one agent), the
Hessian by the backward recursion ``S_i = Q G_i + A_{i+1}' S_{i+1}``, ``H_ij = B_i' S_i[:, j]``
(lower blocks, about a quarter of the multiplications of the block product) and the gradient
by the adjoint. The model stays CasADi's; the kernel is plain linear algebra and geometry.
Without the library (no gcc) each method runs the numpy original, with the same answers to
rounding; :func:`cnmpc_node.native.summary` says which one a controller took.
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass

import numpy as np

from cnmpc_node import native
from cnmpc_node.condensed import (
    CostMatrices,
    Rollout,
    agent_costs,
    end_sensitivities,
    gauss_newton_qp,
    linearised_rows,
    position_sensitivities,
)
from cnmpc_node.kernel_calls import KernelArguments, kernel_function
from cnmpc_node.model import NU, NX, FloatArray
from cnmpc_node.separation import (
    BEHIND,
    FLAT_BELOW,
    PLANE_EPS,
    TIE_BREAK_RAMP,
    TIE_BREAK_RANGE,
    VERTICAL_BLEND,
    corridor_rows,
    split_planes,
)

END_ROWS = NX - 3
"""End-state components the terminal rows hold at rest: velocity (3), roll, pitch."""


@dataclass(frozen=True)
class AgentQps:
    """The linearisation of the agents solved in one iteration.

    The arrays may be buffers that the next call for as many agents overwrites: they hold for
    one iteration.
    """

    H: FloatArray
    """Gauss-Newton Hessians in ``dU`` (agents, 3N, 3N), with the regularisation."""
    g: FloatArray
    """Gradients in ``dU`` (agents, 3N)."""
    positions: FloatArray
    """``d p_k / dU`` for the stages k = 1..N (agents, N, 3, 3N)."""
    end: FloatArray
    """``d (v_N, roll_N, pitch_N) / dU`` (agents, 5, 3N)."""


def _full(radius: FloatArray, shape: tuple[int, ...]) -> FloatArray:
    """``radius`` broadcast to ``shape`` (intervals, pairs); itself when it has that shape,
    so that :class:`~cnmpc_node.kernel_calls.KernelArguments` sees the same array again."""
    return radius if radius.shape == shape else np.broadcast_to(radius, shape)


class _Buffers:
    """The kernel's inputs, outputs and work space for one agent count, with their addresses."""

    def __init__(self, agents: int, N: int) -> None:
        n = NU * N
        self.X = np.zeros((agents, N, NX))
        self.refs = np.zeros((agents, N, NX))
        self.U = np.zeros((agents, N, NU))
        self.u_prev = np.zeros((agents, NU))
        self.H = np.zeros((agents, n, n))
        self.g = np.zeros((agents, n))
        self.positions = np.zeros((agents, N, 3, n))
        self.end = np.zeros((agents, END_ROWS, n))
        self.work = np.zeros(N * NX * n + 2 * NX * n)
        self.addresses = [
            array.ctypes.data
            for array in (
                self.X,
                self.refs,
                self.U,
                self.u_prev,
                self.H,
                self.g,
                self.positions,
                self.end,
                self.work,
            )
        ]


class QpAssembly:
    """One iteration's pieces for one solver: the agents' :class:`AgentQps` (calling it),
    :meth:`rows`, :meth:`planes`, :meth:`is_safe` and :meth:`costs`, each from the compiled
    kernel when it was built, else in numpy."""

    def __init__(self, rollout: Rollout, cost: CostMatrices) -> None:
        self.N = rollout.N
        self.cost = cost
        self.rollout = rollout
        library = native.load_kernel("condense")
        self.compiled = library is not None
        """Whether ``condense.c`` assembles the QPs (else numpy does)."""
        self._kernel = kernel_function(
            library, "cnmpc_condense", None, [ctypes.c_int] * 2 + [ctypes.c_void_p] * 13
        )
        self._weights = np.concatenate(
            [cost.q_state[:NX], cost.q_rate[:NU], cost.hover[:NU], cost.u_hover[:NU]]
        )
        self._constant = np.ascontiguousarray(cost.constant_hessian)
        self._weights_at = self._weights.ctypes.data
        self._constant_at = self._constant.ctypes.data
        self._jacobians = KernelArguments(float, float)
        self._row_arguments = KernelArguments(
            float, np.int64, np.int64, np.int64, float, float, float
        )
        self._plane_arguments = KernelArguments(float, np.int64, np.int64, float, float)
        self._safe_arguments = KernelArguments(float, np.int64, np.int64, float)
        self._cost_arguments = KernelArguments(float, float, float, float)
        self._buffers: dict[int, _Buffers] = {}
        self._row_kernel = kernel_function(
            library,
            "cnmpc_rows",
            None,
            [ctypes.c_int] * 4
            + [ctypes.c_void_p] * 8
            + [ctypes.c_double] * 2
            + [ctypes.c_void_p] * 4,
        )
        self._rows: dict[tuple[int, int], _RowBuffers] = {}
        self._lazy_kernel = kernel_function(
            library,
            "cnmpc_rows_lazy",
            None,
            [ctypes.c_int] * 4
            + [ctypes.c_void_p] * 8
            + [ctypes.c_double] * 2
            + [ctypes.c_void_p] * 5,
        )
        self.normals: FloatArray | None = None
        """The last :meth:`rows` call's row normals (agents, rows, 3) when it was lazy."""
        self._safe_kernel = kernel_function(
            library,
            "cnmpc_safe",
            ctypes.c_int,
            [ctypes.c_int] * 3 + [ctypes.c_void_p] * 4 + [ctypes.c_double] * 2,
        )
        self._cost_kernel = kernel_function(
            library, "cnmpc_costs", None, [ctypes.c_int] * 2 + [ctypes.c_void_p] * 6
        )
        self._plane_kernel = kernel_function(
            library,
            "cnmpc_planes",
            None,
            [ctypes.c_int] * 3 + [ctypes.c_void_p] * 5 + [ctypes.c_double] * 7 + [ctypes.c_void_p],
        )

        self._bounds_kernel = kernel_function(
            library,
            "cnmpc_bounds",
            None,
            [ctypes.c_int] * 3 + [ctypes.c_void_p] * 9,
        )
        self._bounds_arguments = KernelArguments(np.int64, float, float, float, float, float)
        self._bounds: dict[int, tuple[FloatArray, FloatArray, FloatArray, list[int]]] = {}
        self._mask_kernel = kernel_function(
            library,
            "cnmpc_masks",
            None,
            [ctypes.c_long, ctypes.c_void_p, ctypes.c_void_p]
            + [ctypes.c_double] * 2
            + [ctypes.c_void_p] * 2,
        )
        self._mask_arguments = KernelArguments(float, bool)
        self._masks: dict[tuple[int, ...], tuple[FloatArray, np.ndarray, int, int]] = {}
        self._step_kernel = kernel_function(
            library, "cnmpc_step_inputs", None, [ctypes.c_int] * 3 + [ctypes.c_void_p] * 5
        )
        self._step_arguments = KernelArguments(np.int64, float, float, float)
        self._trust_kernel = kernel_function(
            library,
            "cnmpc_trust",
            None,
            [ctypes.c_int] * 2
            + [ctypes.c_void_p] * 8
            + [ctypes.c_double] * 2
            + [ctypes.c_void_p] * 3,
        )
        self._trust_arguments = KernelArguments(float, float, float, float, float, float, float)
        self._costs_out: dict[int, tuple[FloatArray, FloatArray, int, int]] = {}

    def prepare(self, agents: int) -> None:
        """Build the evaluation for ``agents`` agents now rather than at its first use."""
        self.rollout.prepare(agents)
        if self.compiled and agents not in self._buffers:
            self._buffers[agents] = _Buffers(agents, self.N)

    def __call__(
        self,
        x0: FloatArray,
        inputs: FloatArray,
        states: FloatArray,
        refs: FloatArray,
        u_prev: FloatArray,
    ) -> AgentQps:
        """Linearise the agents of ``x0`` (agents, 8) with inputs (N, agents, 3), their
        rollout ``states`` (N+1, agents, 8), ``refs`` (N, agents, 8) and ``u_prev``."""
        if self._kernel is None:
            G = self.rollout.sensitivities(x0, inputs)
            return linearise(self.cost, G, states, inputs, refs, u_prev)
        agents = x0.shape[0]
        self.prepare(agents)
        _, As, Bs = self.rollout.jacobians(x0, inputs)
        b = self._buffers[agents]
        np.copyto(b.X, states[1:].transpose(1, 0, 2))
        np.copyto(b.refs, refs.transpose(1, 0, 2))
        np.copyto(b.U, inputs.transpose(1, 0, 2))
        np.copyto(b.u_prev, u_prev)
        X_at, refs_at, U_at, u_prev_at, H_at, g_at, positions_at, end_at, work_at = b.addresses
        As_at, Bs_at = self._jacobians(As, Bs)
        self._kernel(
            agents,
            self.N,
            As_at,
            Bs_at,
            X_at,
            refs_at,
            U_at,
            u_prev_at,
            self._weights_at,
            self._constant_at,
            H_at,
            g_at,
            positions_at,
            end_at,
            work_at,
        )
        return AgentQps(b.H, b.g, b.positions, b.end)

    def rows(
        self,
        planes: FloatArray,
        pairs: tuple[np.ndarray, np.ndarray],
        slots: np.ndarray,
        radius: FloatArray,
        ids: np.ndarray,
        states: FloatArray,
        qps: AgentQps,
        buffer: float,
        tolerance: float,
        lazy: bool = False,
    ) -> tuple[FloatArray, FloatArray, FloatArray, np.ndarray]:
        """Return the agents ``ids``' corridor rows (:func:`cnmpc_node.separation.
        corridor_rows` of ``planes``) linearised as :func:`cnmpc_node.condensed.
        linearised_rows` does, around their rollout ``states`` (N+1, len(ids), 8) and
        ``qps``; in one compiled call when the kernel was built (buffers that hold for one
        iteration, as :class:`AgentQps`).

        With ``lazy`` and the kernel, the dense corridor rows are not written (``A`` holds
        whatever an earlier call left there; the terminal rows are written): :attr:`normals`
        holds every corridor row's normal instead, from which ``agentqp.c``'s lazy loop
        builds the rows its QP takes and checks the others. Without ``lazy`` or the kernel
        every row is written and :attr:`normals` is None."""
        self.normals = None
        if self._row_kernel is None:
            rows = corridor_rows(planes, pairs, slots, radius, ids)
            return linearised_rows(rows, states, qps.positions, qps.end, buffer, tolerance)
        N, agents, K = self.N, ids.size, slots.shape[1]
        out = self._rows.get((agents, K))
        if out is None:
            out = self._rows[(agents, K)] = _RowBuffers(agents, N, 2 * K)
        at = self._row_arguments(
            planes, pairs[0], ids, slots, _full(radius, planes.shape[:2]), qps.positions, qps.end
        )
        np.copyto(out.X, states[1:].transpose(1, 0, 2))
        lazy_rows = lazy and self._lazy_kernel is not None
        kernel = self._lazy_kernel if lazy_rows else self._row_kernel
        kernel(
            agents,
            N,
            K,
            planes.shape[1],
            *at[:5],
            out.addresses[0],
            *at[5:],
            buffer,
            tolerance,
            *out.addresses[1:],
            *((out.normals_at,) if lazy_rows else ()),
        )
        self.normals = out.normals if lazy_rows else None
        return out.A, out.lba, out.slack, out.exists

    def planes(
        self,
        states: FloatArray,
        pairs: tuple[np.ndarray, np.ndarray],
        d_goal: FloatArray,
        radius: FloatArray,
        tie_break: float,
    ) -> FloatArray:
        """Return :func:`cnmpc_node.separation.split_planes`, in one compiled call when the
        kernel was built."""
        if self._plane_kernel is None:
            return split_planes(states, pairs, d_goal, radius, tie_break)
        intervals, agents = states.shape[0] - 1, states.shape[1]
        count = pairs[0].size
        states_at, first_at, second_at, goal_at, clearance_at = self._plane_arguments(
            states, pairs[0], pairs[1], d_goal, _full(radius, (intervals, count))
        )
        out = np.empty((intervals, count, 5))
        self._plane_kernel(
            intervals,
            agents,
            count,
            states_at,
            first_at,
            second_at,
            goal_at,
            clearance_at,
            tie_break,
            TIE_BREAK_RAMP,
            TIE_BREAK_RANGE,
            BEHIND,
            VERTICAL_BLEND,
            PLANE_EPS,
            FLAT_BELOW,
            out.ctypes.data,
        )
        return out

    def is_safe(
        self,
        states: FloatArray,
        pairs: tuple[np.ndarray, np.ndarray],
        radius: FloatArray,
        tolerance: float,
    ) -> bool | None:
        """Tell whether every state is finite and every pair's chords between samples keep
        ``radius - tolerance`` (intervals, pairs), in one compiled call; None when the kernel
        was not built (the caller checks in numpy)."""
        if self._safe_kernel is None:
            return None
        intervals, agents = states.shape[0] - 1, states.shape[1]
        count = pairs[0].size
        at = self._safe_arguments(states, pairs[0], pairs[1], _full(radius, (intervals, count)))
        return bool(self._safe_kernel(intervals, agents, count, *at, tolerance, PLANE_EPS))

    def costs(
        self, states: FloatArray, inputs: FloatArray, refs: FloatArray, u_prev: FloatArray
    ) -> FloatArray:
        """Return :func:`cnmpc_node.condensed.agent_costs`, in one compiled call when the
        kernel was built."""
        if self._cost_kernel is None:
            return agent_costs(self.cost, states, inputs, refs, u_prev)
        agents, N = states.shape[1], states.shape[0] - 1
        out = np.empty(agents)
        self._cost_kernel(
            agents,
            N,
            *self._cost_arguments(states, inputs, refs, u_prev),
            self._weights_at,
            out.ctypes.data,
        )
        return out

    def bounds(
        self,
        ids: np.ndarray,
        inputs: FloatArray,
        trust: FloatArray,
        scale: FloatArray,
        lower: FloatArray,
        upper: FloatArray,
    ) -> tuple[FloatArray, FloatArray, FloatArray] | None:
        """Return the agents ``ids``' inputs (N, agents, 3) as (len(ids), 3N), stage first,
        and the bounds of their QPs in ``dU``: ``max(lower - U, -trust * scale[id])`` and
        ``max(min(upper - U, trust * scale[id]), lbx)``, as ``sqp.CorridorSqp._step`` has
        them in numpy (the same operations, so the same values); buffers that hold for one
        iteration. None without the kernel (the caller does it in numpy)."""
        if self._bounds_kernel is None:
            return None
        movers, (N, agents) = ids.size, inputs.shape[:2]
        out = self._bounds.get(movers)
        if out is None:
            U, lbx, ubx = (np.zeros((movers, NU * N)) for _ in range(3))
            out = self._bounds[movers] = (U, lbx, ubx, [a.ctypes.data for a in (U, lbx, ubx)])
        at = self._bounds_arguments(ids, inputs, trust, scale, lower, upper)
        self._bounds_kernel(movers, agents, N, *at, *out[3])
        return out[0], out[1], out[2]

    def masks(
        self, slack: FloatArray, real: np.ndarray, soft_below: float, active_slack: float
    ) -> tuple[FloatArray, np.ndarray] | None:
        """Return ``(slack < -soft_below)`` as floats (the rows that share the QP's slack)
        and ``real & (slack < active_slack)`` (the rows of the first solve), in one call;
        buffers that hold for one iteration. None without the kernel."""
        if self._mask_kernel is None:
            return None
        out = self._masks.get(slack.shape)
        if out is None:
            soft, first = np.zeros(slack.shape), np.zeros(slack.shape, dtype=bool)
            out = self._masks[slack.shape] = (soft, first, soft.ctypes.data, first.ctypes.data)
        slack_at, real_at = self._mask_arguments(slack, real)
        self._mask_kernel(slack.size, slack_at, real_at, soft_below, active_slack, *out[2:])
        return out[0], out[1]

    def step_inputs(
        self, ids: np.ndarray, inputs: FloatArray, U: FloatArray, dU: FloatArray
    ) -> FloatArray | None:
        """Return a copy of ``inputs`` (N, agents, 3) whose agents ``ids`` fly ``U + dU``
        (len(ids), 3N, stage first); None without the kernel."""
        if self._step_kernel is None:
            return None
        N, agents = inputs.shape[:2]
        out = np.empty((N, agents, NU))
        at = self._step_arguments(ids, inputs, U, dU)
        self._step_kernel(ids.size, agents, N, *at, out.ctypes.data)
        return out

    def adapt_trust(
        self,
        states: FloatArray,
        inputs: FloatArray,
        new_states: FloatArray,
        new_inputs: FloatArray,
        refs: FloatArray,
        u_prev: FloatArray,
        predicted: FloatArray,
        scale: FloatArray,
        limits: tuple[float, float],
    ) -> FloatArray | None:
        """Return the trust-region factors ``scale`` (agents) after one step, as
        ``sqp.CorridorSqp._adapt_trust`` makes them in numpy from the agents' :meth:`costs`
        before and after and the QPs' ``predicted`` changes (the same operations, so the same
        values), within ``limits``. ``scale`` is updated in place when it is a contiguous
        float array (else a new array is returned). None without the kernel."""
        if self._trust_kernel is None:
            return None
        agents, N = states.shape[1], states.shape[0] - 1
        own = scale.dtype == np.float64 and scale.flags.c_contiguous and scale.flags.writeable
        scale = scale if own else np.array(scale, dtype=float)
        out = self._costs_out.get(agents)
        if out is None:
            before, after = np.zeros(agents), np.zeros(agents)
            out = self._costs_out[agents] = (before, after, before.ctypes.data, after.ctypes.data)
        at = self._trust_arguments(states, inputs, new_states, new_inputs, refs, u_prev, predicted)
        self._trust_kernel(
            agents, N, *at[:6], self._weights_at, at[6], *limits, *out[2:], scale.ctypes.data
        )
        return scale


class _RowBuffers:
    """The row kernel's outputs for one agent count and row count, with their addresses."""

    def __init__(self, agents: int, N: int, R: int) -> None:
        m, n = N * R + 2 * END_ROWS, NU * N
        self.X = np.zeros((agents, N, NX))
        self.A = np.zeros((agents, m, n))
        self.lba = np.zeros((agents, m))
        self.slack = np.zeros((agents, m))
        self.exists = np.zeros((agents, m), dtype=bool)
        self.normals = np.zeros((agents, m, 3))
        self.normals_at = self.normals.ctypes.data
        self.addresses = [
            array.ctypes.data for array in (self.X, self.A, self.lba, self.slack, self.exists)
        ]


def linearise(
    cost: CostMatrices,
    G: FloatArray,
    states: FloatArray,
    inputs: FloatArray,
    refs: FloatArray,
    u_prev: FloatArray,
) -> AgentQps:
    """Return :class:`AgentQps` from the whole sensitivities ``G`` (agents, 8N, 3N), in numpy."""
    H, g = gauss_newton_qp(cost, states, G, inputs, refs, u_prev)
    return AgentQps(H, g, position_sensitivities(G), end_sensitivities(G))

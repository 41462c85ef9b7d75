"""Single-shooting linearisation and the dense per-agent QP of the SQP solver.

With the collision coupling replaced by per-agent corridor rows (see
:func:`cnmpc_node.separation.corridor_rows`) the CNMPC separates into one small problem per
agent with the inputs ``U`` (N x 3) as the only unknowns. Each SQP iteration rolls every
agent's inputs through the exact RK4 model, so every iterate is dynamically consistent and
can be checked for safety as it stands, and linearises the states around that rollout:
``x_k(U + dU) ~ x_k + G_k dU``. The cost of Eq. 6 is quadratic in the states and inputs, so
its Gauss-Newton Hessian is exact for the linearised states.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Any

import casadi as ca
import numpy as np

from cnmpc_fleet.spec.model import NmpcSpec
from cnmpc_node import native
from cnmpc_node.casadi_buffer import BufferedFunction
from cnmpc_node.daqp_build import installed_target, tuned_build_runs_here
from cnmpc_node.model import NU, NX, FloatArray, ModelParameters, hover_input, rk4_step

REGULARISATION = 1e-6
"""Added to the QP Hessian's diagonal so it stays positive definite with zero weights."""


class Rollout:
    """Roll all agents' inputs through the model and return the sensitivities ``dX/dU``.

    CasADi returns the per-step Jacobians ``A_k = dF/dx``, ``B_k = dF/du`` along the rollout
    and numpy chains them (``G_{k+1} = A_k G_k + [.. B_k ..]``) batched over agents, which is
    several times cheaper than differentiating the whole rollout symbolically. The CasADi
    part runs compiled when ``make build-native`` built it (:mod:`cnmpc_node.native`).
    """

    def __init__(self, params: ModelParameters, dt: float, N: int) -> None:
        F = rk4_step(params, dt)
        x = ca.SX.sym("x", NX)
        u = ca.SX.sym("u", NU)
        x_next = F(x, u)
        step = ca.Function("step", [x, u], [x_next, ca.jacobian(x_next, x), ca.jacobian(x_next, u)])
        x0 = ca.SX.sym("x0", NX)
        U = ca.SX.sym("U", NU, N)
        X, A, B = [x0], [], []
        for k in range(N):
            xk, Ak, Bk = step(X[-1], U[:, k])
            X.append(xk)
            A.append(ca.densify(Ak))
            B.append(ca.densify(Bk))
        outputs = [ca.horzcat(*X[1:]), ca.horzcat(*A), ca.horzcat(*B)]
        self.N = N
        self.per_agent = ca.Function(f"rollout_jacobians_{N}", [x0, U], outputs)
        """One agent's rollout and step Jacobians, as CasADi built it."""
        self._f = native.load(self.per_agent)
        self._mapped: dict[int, BufferedFunction] = {}

    def __call__(self, x0: FloatArray, inputs: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Return states (N+1, agents, 8) and ``G`` (agents, 8N, 3N).

        ``x0`` is (agents, 8) and ``inputs`` (N, agents, 3).
        """
        Xs, G = self._evaluate(x0, inputs)
        agents = x0.shape[0]
        states = np.concatenate([x0[None], Xs.reshape(agents, self.N, NX).transpose(1, 0, 2)])
        return states, G

    def sensitivities(self, x0: FloatArray, inputs: FloatArray) -> FloatArray:
        """Return only ``G`` (agents, 8N, 3N), for a solver that has the states already."""
        return self._evaluate(x0, inputs)[1]

    def prepare(self, agents: int) -> None:
        """Build the evaluation for ``agents`` agents now rather than at its first use."""
        if agents not in self._mapped:
            self._mapped[agents] = BufferedFunction(self._f.map(agents))

    def jacobians(
        self, x0: FloatArray, inputs: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Return the compiled function's buffers: the states after each step (agents, N, 8),
        ``A_k`` and ``B_k`` (agents, N, 8, 8 and agents, N, 3, 8, each block column-major).

        The buffers are the evaluation's own: its next call for as many agents overwrites them.
        """
        agents = x0.shape[0]
        self.prepare(agents)
        Xs, As, Bs = self._mapped[agents](x0.ravel(), inputs.transpose(1, 0, 2).ravel())
        return Xs, As, Bs

    def _evaluate(self, x0: FloatArray, inputs: FloatArray) -> tuple[FloatArray, FloatArray]:
        agents, N = x0.shape[0], self.N
        Xs, As, Bs = self.jacobians(x0, inputs)
        A = As.reshape(agents, N, NX, NX).transpose(0, 1, 3, 2)
        B = Bs.reshape(agents, N, NU, NX).transpose(0, 1, 3, 2)
        G = np.zeros((agents, N, NX, N * NU))
        G[:, 0, :, :NU] = B[:, 0]
        for k in range(1, N):
            np.matmul(A[:, k], G[:, k - 1, :, : k * NU], out=G[:, k, :, : k * NU])
            G[:, k, :, k * NU : (k + 1) * NU] = B[:, k]
        return Xs, G.reshape(agents, N * NX, N * NU)


if tuned_build_runs_here():
    try:
        import daqp
    except ImportError:  # a virtualenv made before daqp was a dependency: CasADi's plugin
        daqp = None
else:  # daqp built for x86-64-v3 on a CPU without it (an image on an older node): the plugin
    daqp = None


def daqp_package() -> Any | None:
    """Return the ``daqp`` package the QPs go to, or None when CasADi's plugin solves them."""
    return daqp


def qp_backend() -> str:
    """Return which DAQP solves the corridor QPs, for the controller's start-up log line."""
    if daqp is not None:
        return f"daqp package ({installed_target()} build)"
    if not tuned_build_runs_here():
        return "CasADi's DAQP plugin (the installed daqp needs x86-64-v3, which this CPU lacks)"
    return "CasADi's DAQP plugin (the daqp package is not installed)"


ACTIVE = 1
"""DAQP's ``sense`` flag of a bound or row in the working set a solve starts from."""
LOWER = 2
"""DAQP's ``sense`` flag: the active side is the lower bound (negative multiplier)."""

ROW_STEP = 8
"""Without the ``daqp`` package: CasADi's DAQP plugin has a fixed row count, so a QP is padded
to the next multiple of this (DAQP pays 0.5-1 us per padding row)."""


class DenseQp:
    """DAQP on dense QPs of up to ``rows`` rows, on preallocated buffers.

    With ``slack_cost`` (linear, quadratic) the QP gets one more variable, a slack ``s >= 0``
    with that cost, which the rows marked ``soft`` share (``A x + s >= lba``). Its parts of
    the data are written once, here, not on every solve. Each solve passes DAQP only the
    rows it has. DAQP is the ``daqp`` package (0.11) when it is installed, else CasADi's DAQP
    plugin (the answers agree to rounding; the plugin is slower). Measured on the QPs of
    recorded solves (CPU time, against CasADi 3.8.2's plugin, which sets DAQP up anew on
    every call and has no warm start): the package takes 0.65-0.69 of the plugin's time per
    QP, and whole 7- to 14-agent solves 0.85-0.96 of their time.
    """

    def __init__(self, n: int, rows: int, slack_cost: tuple[float, float] | None = None) -> None:
        self.n = n
        self.rows = rows
        self.soft = slack_cost is not None
        size = n + 1 if self.soft else n
        self._size = size
        self._h = np.zeros((size, size))
        self._g = np.zeros(size)
        self._a = np.zeros((rows, size))
        self._upper = np.full(size + rows, np.inf)
        self._lower = np.zeros(size + rows)
        if slack_cost is not None:
            self._g[n] = slack_cost[0]
            self._h[n, n] = slack_cost[1]
        self._plugins: dict[int, BufferedFunction] = {}
        self._m = 0
        self._sense = np.zeros(size + rows, dtype=np.intc)
        """DAQP's start for each bound and row of the QP being grown (:meth:`start`): the
        working set of its last solve, the rows added since inactive."""
        self._multipliers: FloatArray | None = None
        """The multipliers of the last solve of that QP, until rows are added to it."""
        self.iterations = 0
        """DAQP's iterations in the last :meth:`resolve`."""

    def solve(
        self,
        H: FloatArray,
        g: FloatArray,
        A: FloatArray,
        lba: FloatArray,
        lbx: FloatArray,
        ubx: FloatArray,
        soft: FloatArray | None = None,
    ) -> FloatArray | None:
        """Solve ``min 1/2 x'Hx + g'x, A x >= lba, lbx <= x <= ubx``; None if DAQP fails.

        ``A`` may have fewer rows than the solver. With a slack, ``soft`` (rows,) is the
        slack's coefficient in each row and the answer is ``x`` without it.
        """
        self.start(H, g, lbx, ubx)
        self.add_rows(A, lba, soft)
        return self.resolve()

    def start(self, H: FloatArray, g: FloatArray, lbx: FloatArray, ubx: FloatArray) -> None:
        """Begin a QP whose rows come in later (:meth:`add_rows`), solved with :meth:`resolve`
        as often as rows are added: its cost and bounds are written once, here."""
        n = self.n
        self._h[:n, :n] = H
        self._g[:n] = g
        self._lower[:n] = lbx
        self._upper[:n] = ubx
        self._m = 0
        self._sense[: self._size] = 0
        self._multipliers = None

    def add_rows(self, A: FloatArray, lba: FloatArray, soft: FloatArray | None = None) -> None:
        """Append rows ``A x (+ soft s) >= lba`` to the QP begun by :meth:`start`."""
        m, k, n, size = self._m, A.shape[0], self.n, self._size
        if m + k > self.rows:
            raise ValueError(f"{m + k} rows, more than the {self.rows} this QP was built for")
        if self._multipliers is not None:
            sense = self._sense[: size + m]
            sense[:] = 0
            sense[self._multipliers > 0.0] = ACTIVE
            sense[self._multipliers < 0.0] = ACTIVE | LOWER
            self._multipliers = None
        self._a[m : m + k, :n] = A
        if self.soft:
            self._a[m : m + k, n] = 0.0 if soft is None else soft
        self._lower[size + m : size + m + k] = lba
        self._sense[size + m : size + m + k] = 0
        self._m = m + k

    def resolve(self) -> FloatArray | None:
        """Solve the QP begun by :meth:`start` with the rows added so far; None if DAQP fails.

        DAQP starts from the working set of the previous solve of this QP (none after
        :meth:`start`): the rows added since are all it lacked, so it only has to bring in
        those that bind and let go of what they make slack, instead of building the working
        set again from nothing. The answer is the same QP's, to DAQP's tolerances.
        """
        m, n, size = self._m, self.n, self._size
        if daqp is None:
            x = self._plugin_solve(m)
        else:
            sense = self._sense[: size + m]
            upper, lower = self._upper[: size + m], self._lower[: size + m]
            x, _, exitflag, info = daqp.solve(self._h, self._g, self._a[:m], upper, lower, sense)
            self.iterations = int(info["iterations"])
            if exitflag != 1:
                return None
            self._multipliers = info["lam"]
        if x is None or not np.all(np.isfinite(x)):
            return None
        return np.asarray(x[:n], dtype=float)

    def _plugin_solve(self, m: int) -> FloatArray | None:
        """Solve the first ``m`` rows with CasADi's DAQP plugin, padded with ``0 >= -1``."""
        rows = -(-max(m, 1) // ROW_STEP) * ROW_STEP
        plugin = self._plugins.get(rows)
        if plugin is None:
            structure = {
                "h": ca.Sparsity.dense(self._size, self._size),
                "a": ca.Sparsity.dense(rows, self._size),
            }
            solver = ca.conic("corridor_qp", "daqp", structure, {"error_on_fail": False})
            plugin = self._plugins[rows] = BufferedFunction(solver)
        a = np.zeros((rows, self._size))
        a[:m] = self._a[:m]
        lba = np.full(rows, -1.0)
        lba[:m] = self._lower[self._size : self._size + m]
        size = self._size
        upper, lower = self._upper[:size], self._lower[:size]
        no_upper = np.full(rows, np.inf)
        x = plugin(self._h.T.ravel(), self._g, a.T.ravel(), lba, no_upper, lower, upper)[0]
        return x.copy() if plugin.stats()["success"] else None


@dataclass(frozen=True)
class CostMatrices:
    """The constant parts of Eq. 6 in the stacked per-agent input vector ``vec(U)``."""

    q_state: FloatArray
    """Qx tiled over stages 1..N (8N)."""
    rate: FloatArray
    """``D^T Qdu D`` (3N x 3N), D the first difference with the last applied input."""
    hover: FloatArray
    """Qu tiled over stages 0..N-1 (3N)."""
    q_rate: FloatArray
    D: FloatArray
    u_hover: FloatArray

    @cached_property
    def constant_hessian(self) -> FloatArray:
        """Return the input part of the QP Hessian, which does not change between solves."""
        return 2.0 * (self.rate + np.diag(self.hover)) + REGULARISATION * np.eye(len(self.hover))

    @classmethod
    def from_spec(cls, spec: NmpcSpec) -> CostMatrices:
        """Tile the spec's weights over the horizon."""
        N = spec.horizon
        w = spec.weights
        n_u = NU * N
        D = np.eye(n_u) - np.eye(n_u, k=-NU)
        q_rate = np.tile(np.asarray(w.input_rate, dtype=float), N)
        return cls(
            q_state=np.tile(np.asarray(w.state, dtype=float), N),
            rate=D.T @ (q_rate[:, None] * D),
            hover=np.tile(np.asarray(w.input_hover, dtype=float), N),
            q_rate=q_rate,
            D=D,
            u_hover=np.tile(hover_input(ModelParameters.from_spec(spec)), N),
        )


def agent_costs(
    cost: CostMatrices,
    states: FloatArray,
    inputs: FloatArray,
    refs: FloatArray,
    u_prev: FloatArray,
) -> FloatArray:
    """Return Eq. 6 of each agent (agents,) for states (N+1, agents, 8) and inputs."""
    agents = states.shape[1]
    U = inputs.transpose(1, 0, 2).reshape(agents, -1)
    e = (states[1:] - refs).transpose(1, 0, 2).reshape(agents, -1)
    step = U @ cost.D.T
    step[:, :NU] -= u_prev
    hover = U - cost.u_hover
    return np.asarray(
        (e * e) @ cost.q_state + (step * step) @ cost.q_rate + (hover * hover) @ cost.hover
    )


def gauss_newton_qp(
    cost: CostMatrices,
    states: FloatArray,
    G: FloatArray,
    inputs: FloatArray,
    refs: FloatArray,
    u_prev: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """Return every agent's QP Hessian (agents, 3N, 3N) and gradient (agents, 3N) in ``dU``.

    ``states`` (N+1, agents, 8) is the rollout of ``inputs`` (N, agents, 3); ``refs`` is
    (N, agents, 8) for stages 1..N and ``u_prev`` (agents, 3) the last applied input.
    """
    agents = states.shape[1]
    U = inputs.transpose(1, 0, 2).reshape(agents, -1)
    e = (states[1:] - refs).transpose(1, 0, 2).reshape(agents, -1)
    step = U @ cost.D.T
    step[:, :NU] -= u_prev
    H = _state_hessian(G, cost.q_state)
    H *= 2.0
    H += cost.constant_hessian
    Gt = G.transpose(0, 2, 1)
    g = 2.0 * (
        (Gt @ (cost.q_state * e)[..., None])[..., 0]
        + (step * cost.q_rate) @ cost.D
        + (U - cost.u_hover) * cost.hover
    )
    return H, g


HESSIAN_BLOCKS = 3
"""Stage blocks of :func:`_state_hessian`: the product skips the blocks that are zero."""


def _state_hessian(G: FloatArray, q: FloatArray) -> FloatArray:
    """Return ``G' diag(q) G`` per agent, using that ``G`` is block lower triangular.

    The inputs of stages ``j..`` move only the states after them, so the block of the
    Hessian between input blocks ``i >= j`` sums over the state rows from block ``i`` on:
    about half the work of the dense product.
    """
    agents, rows, n = G.shape
    N = n // NU
    W = G * q[:, None]
    H = np.empty((agents, n, n))
    edges = [round(b * N / HESSIAN_BLOCKS) for b in range(HESSIAN_BLOCKS + 1)]
    for i in range(HESSIAN_BLOCKS):
        ci = slice(edges[i] * NU, edges[i + 1] * NU)
        later = slice(edges[i] * (rows // N), None)
        Gi = G[:, later, ci].transpose(0, 2, 1)
        for j in range(i + 1):
            cj = slice(edges[j] * NU, edges[j + 1] * NU)
            np.matmul(Gi, W[:, later, cj], out=H[:, ci, cj])
            if i != j:
                H[:, cj, ci] = H[:, ci, cj].transpose(0, 2, 1)
    return H


def row_lower_bound(slack: FloatArray, buffer: float) -> FloatArray:
    """Return the lower bound of ``A dU`` of rows with ``slack`` [m] at the rollout.

    The row's target slack after the step is

    * ``buffer`` [m] when the rollout has that much slack, so that the exact rollout of the
      step, which differs from the linearisation by second-order terms, still keeps it;
    * the current slack when it is smaller, so that keeping the rollout (``dU = 0``) is
      always feasible when the rollout keeps its corridors;
    * zero for a violated row (the QP softens those, see :mod:`cnmpc_node.sqp`).
    """
    return np.asarray(np.clip(slack, 0.0, buffer) - slack)


def position_sensitivities(G: FloatArray) -> FloatArray:
    """Return ``d p_k / dU`` (agents, N, 3, 3N) of the stages 1..N, a view of ``G``."""
    agents, n = G.shape[0], G.shape[-1]
    return G.reshape(agents, -1, NX, n)[:, :, :3, :]


def end_sensitivities(G: FloatArray) -> FloatArray:
    """Return ``d (v_N, roll_N, pitch_N) / dU`` (agents, 5, 3N), a view of ``G``."""
    agents, n = G.shape[0], G.shape[-1]
    return G.reshape(agents, -1, NX, n)[:, -1, 3:, :]


def linearised_rows(
    rows: FloatArray,
    states: FloatArray,
    positions: FloatArray,
    end: FloatArray,
    buffer: float,
    tolerance: float,
) -> tuple[FloatArray, FloatArray, FloatArray, np.ndarray]:
    """Linearise every agent's corridor rows ``a . p_k >= b`` and terminal rows around its
    rollout, in one row matrix per agent.

    ``rows`` (N, agents, R, 4) are the corridor rows (:func:`cnmpc_node.separation.
    corridor_rows`) of the agents whose rollout ``states`` (N+1, agents, 8), position
    sensitivities (agents, N, 3, 3N) and end-state sensitivities (agents, 5, 3N) are given
    (:func:`position_sensitivities`, :func:`end_sensitivities`). Returns per agent the row
    matrix (agents, N R + 10, 3N), the lower bounds of ``A dU``, the slack of each row at
    the rollout (agents, N R + 10), and which rows exist (the others read ``0 >= -1``). The
    corridor rows come first, then the ten rows of :func:`terminal_rows`. Each corridor
    row's target is :func:`row_lower_bound`'s.
    """
    N, agents, R = rows.shape[:3]
    n = positions.shape[-1]
    a = rows[..., :3].transpose(1, 0, 2, 3)
    b = rows[..., 3].transpose(1, 0, 2)
    p = states[1:, :, :3].transpose(1, 0, 2)
    corridor = N * R
    A = np.empty((agents, corridor + 2 * (NX - 3), n))
    np.matmul(a, positions, out=A[:, :corridor].reshape(agents, N, R, n))
    end_A, end_lba, end_slack = terminal_rows(states, end, tolerance)
    A[:, corridor:] = end_A
    slack = np.einsum("akrj,akj->akr", a, p) - b
    lba = row_lower_bound(slack, buffer)
    exists = np.any(a != 0.0, axis=-1)
    return (
        A,
        np.concatenate([lba.reshape(agents, -1), end_lba], axis=1),
        np.concatenate([slack.reshape(agents, -1), end_slack], axis=1),
        np.concatenate([exists.reshape(agents, -1), np.ones(end_lba.shape, dtype=bool)], axis=1),
    )


def terminal_rows(
    states: FloatArray, end: FloatArray, tolerance: float
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Linearise ``|v_N|, |roll_N|, |pitch_N| <= tolerance`` (each as two rows) per agent.

    A plan that ends at rest stays safe when hover is appended to it, so the shifted plan
    that starts the next solve keeps every corridor row and that QP is feasible from its
    start. ``end`` (agents, 5, 3N) are the end state's sensitivities
    (:func:`end_sensitivities`). Returns the rows (agents, 10, 3N), the lower bounds of
    ``A dU`` and the slacks.
    """
    end_state = states[-1, :, 3:]
    slack = np.concatenate([tolerance + end_state, tolerance - end_state], axis=1)
    A = np.concatenate([end, -end], axis=1)
    return A, -slack, slack

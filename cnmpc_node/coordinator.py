"""Where a tight crowd's pairs split: a small coupled QP over all agents' coarse moves.

The corridors (:mod:`cnmpc_node.separation`) split every pair at one offset ``c`` per plane
end: agent ``i`` keeps ``n . p_i >= c + R/2`` and agent ``l`` keeps ``n . p_l <= c - R/2``.
Any ``c`` keeps the pair safe, as long as both use the same one. Through the middle of the
current plan, the split pins each pair's middle along ``n``: a pair can move apart, turn or
slide along its plane, but not move together along ``n`` by more than its spare distance.
Agents at rest on a grid just above the safety spacing (``dense-grid``: 0.9 m apart, the
rows ask for 0.846 m) have under 3 cm of it each, so a crowd that must turn as one (a
roundabout) built that motion up over about ten control steps, where the coupled NLP turns it
in one or two. Measured on dense-grid-10 (lockstep, N = 20):

* in one coupled QP over all agents with the same rows (not split), the middles of the
  pairs whose rows bind moved 0.44-0.50 m along ``n`` (median; up to 2.2 m) in the first
  solves, and under 5 mm once the crowd turned; that solver arrived in 2.6 s, the split
  one in 3.2 s and ipopt-warm in 2.4 s;
* handing the split solver ipopt-warm's first plan, it arrived in 2.6 s: the time is lost
  in the first second, while the crowd starts from rest.

:class:`Coordinator` estimates those moves: one QP over every agent's input change, held
constant over :data:`BLOCKS` blocks of the horizon (9 unknowns per agent instead of 60), with
the agents' own Gauss-Newton cost, box and trust region, terminal rest and the pair rows
``n . (p_i - p_l) >= R`` (coupled, not split) of the pairs within :data:`ROW_SLACK` of
theirs, at every :data:`STRIDE`-th stage. The middles of its predicted positions are where the
corridors then split (:func:`cnmpc_node.separation.split_at`). The agents' QPs stay one per
agent and exact, so the safety argument is untouched; the current plan may violate a row
split at a predicted middle, and such rows share the QP's slack (:mod:`cnmpc_node.sqp`).

It runs only where the split pins a crowd (:meth:`Coordinator.due`): some pair closer than
``R`` + :data:`START_GAP`, both agents slower than :data:`START_SPEED` and one of them more
than :data:`START_AWAY` from its goal. Run at every solve of every file instead, it made the
dense grids arrive sooner but random-planar-7, line-swap-7, close-goals-7 and
layered-swap-10 0.2-0.9 s later (its coarse moves misplace the splits of pairs that swap in
flight), and it cost 1-16 ms per solve.
"""

from __future__ import annotations

import numpy as np

from cnmpc_node.assembly import AgentQps
from cnmpc_node.condensed import DenseQp, row_lower_bound, terminal_rows
from cnmpc_node.model import NU, NX, FloatArray

BLOCKS = 3
"""Blocks of the horizon over which the coordinator holds each input change constant.
Measured on the dense grids (lockstep, N = 20): 3 arrived as soon as 4 and at half the QP
time; 2 was no better than splitting at the plan's middles, and 6 or 10 were worse on
dense-grid-10 (4.1-4.5 s)."""
ROW_SLACK = 0.2
"""Pair rows with more slack [m] than this at the current plan stay out of the coordinator;
its answer is only where the pairs split, and the agents' QPs keep every row."""
STRIDE = 2
"""The coordinator's pair rows are at every ``STRIDE``-th stage (and the last): half the
rows of all stages, with the same arrivals; every fourth stage arrived later on
dense-grid-14 (3.1-3.4 s against 2.9 s)."""
START_GAP = 0.1
"""A pair is tight when its agents are closer than ``R`` plus this [m]."""
START_SPEED = 0.15
"""Agents slower than this [m/s] are at rest for :meth:`Coordinator.due`. With 0.15 the
coordinator ran in the first two solves of the dense-grid runs (from hover, and 0.1 s
later) and the arrivals were those of 0.3, which ran it in 2-4: each run at 14 agents costs
12-20 ms of CPU, and the third and fourth fell into the run's p95; with 0.05 (the first
solve only) dense-grid-10 arrived 0.1-0.2 s later over five start jitters."""
START_AWAY = 0.5
"""A pair with an agent farther than this [m] from its goal still has to go somewhere."""


def stage_blocks(horizon: int, blocks: int) -> np.ndarray:
    """Return the block (0 .. blocks-1) of each of the ``horizon`` stages, in order."""
    return np.minimum(np.arange(horizon) * blocks // horizon, blocks - 1)


def block_basis(horizon: int, blocks: int) -> FloatArray:
    """Return the (3N, 3 blocks) 0/1 matrix that holds each input change over its block."""
    block = stage_blocks(horizon, blocks)
    basis = np.zeros((horizon, NU, blocks, NU))
    for u in range(NU):
        basis[np.arange(horizon), u, block, u] = 1.0
    return basis.reshape(horizon * NU, blocks * NU)


class Coordinator:
    """The coupled coarse QP of one (agents, horizon) and the test of when it runs."""

    def __init__(
        self,
        horizon: int,
        agents: int,
        pairs: tuple[np.ndarray, np.ndarray],
        slack_cost: tuple[float, float],
    ) -> None:
        self.N = horizon
        self.agents = agents
        self.pairs = pairs
        self.basis = block_basis(horizon, BLOCKS)
        self.width = self.basis.shape[1]
        self.stages = np.unique(np.r_[np.arange(STRIDE, horizon + 1, STRIDE), horizon])
        self._block_starts = np.flatnonzero(np.diff(np.r_[-1, stage_blocks(horizon, BLOCKS)]))
        rows = pairs[0].size * self.stages.size + 2 * (NX - 3) * agents
        self._qp = DenseQp(agents * self.width, max(rows, 1), slack_cost)

    def due(self, x0: FloatArray, goals: FloatArray, radius: float) -> bool:
        """Whether a solve from ``x0`` (agents, 8) towards ``goals`` (agents, 3) should split
        at predicted middles: some pair tight (closer than ``radius`` + :data:`START_GAP`),
        at rest and not home (see the module docstring)."""
        if self.pairs[0].size == 0:
            return False
        speed = np.linalg.norm(x0[:, 3:6], axis=-1)
        if np.count_nonzero(speed < START_SPEED) < 2:  # no pair at rest: nothing else to test
            return False
        i, l_ = self.pairs
        p = x0[:, :3]
        gap = np.linalg.norm(p[i] - p[l_], axis=-1) - radius
        away = np.linalg.norm(goals - p, axis=-1)
        rest = np.maximum(speed[i], speed[l_]) < START_SPEED
        to_go = np.maximum(away[i], away[l_]) > START_AWAY
        return bool(np.any((gap < START_GAP) & rest & to_go))

    def middles(
        self,
        states: FloatArray,
        qps: AgentQps,
        planes: FloatArray,
        radius: FloatArray,
        lbx: FloatArray,
        ubx: FloatArray,
        buffer: float,
        tolerance: float,
        soft_below: float,
    ) -> FloatArray | None:
        """Return the pairs' predicted middles (N+1, pairs, 3), or None to keep the plan's.

        ``states`` (N+1, agents, 8) are every agent's rollout, ``qps`` their sensitivities and
        QP cost and ``lbx``, ``ubx`` their bounds in ``dU``; ``planes`` the
        pair planes (only their normals are used) and ``radius`` the clearance per interval
        and pair. Rows are targeted as in :func:`cnmpc_node.condensed.linearised_rows`
        (``buffer``, the current slack when smaller, zero for violated rows, which share
        the slack). None when no pair row is near or the QP fails.
        """
        agents, b = self.agents, self.width
        pi, pl = self.pairs
        p = states[..., :3]
        Gp = qps.positions @ self.basis
        stages = self.stages
        normals = planes[stages - 1, :, :3]
        d = p[stages][:, pi] - p[stages][:, pl]
        slack = np.einsum("rpj,rpj->rp", normals, d) - radius[stages - 1]
        row, pair = np.nonzero(slack < ROW_SLACK)
        if row.size == 0:
            return None
        m = row.size
        normal = normals[row, pair]
        end_A, end_lba, end_slack = terminal_rows(states, qps.end, tolerance)
        ends = end_A @ self.basis
        A = np.zeros((m + ends.shape[0] * ends.shape[1], agents * b))
        columns = np.arange(b)
        at = np.arange(m)[:, None]
        step = stages[row] - 1
        A[at, pi[pair][:, None] * b + columns] = np.einsum("mj,mjb->mb", normal, Gp[pi[pair], step])
        A[at, pl[pair][:, None] * b + columns] = -np.einsum(
            "mj,mjb->mb", normal, Gp[pl[pair], step]
        )
        Hr = np.zeros((agents * b, agents * b))
        per = ends.shape[1]
        for agent in range(agents):
            own = slice(agent * b, (agent + 1) * b)
            A[m + agent * per : m + (agent + 1) * per, own] = ends[agent]
            Hr[own, own] = self.basis.T @ qps.H[agent] @ self.basis
        near = slack[row, pair]
        lba = np.concatenate([row_lower_bound(near, buffer), end_lba.ravel()])
        soft = (np.concatenate([near, end_slack.ravel()]) < -soft_below).astype(float)
        low, high = self._block_bounds(lbx, ubx)
        z = self._qp.solve(Hr, (qps.g @ self.basis).ravel(), A, lba, low, high, soft)
        if z is None:
            return None
        q = p.copy()
        q[1:] += np.einsum("aksb,ab->kas", Gp, z.reshape(agents, b))
        return np.asarray(0.5 * (q[:, pi] + q[:, pl]))

    def _block_bounds(self, lbx: FloatArray, ubx: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Return the bounds of the block unknowns: each block's change stays inside every
        stage's box and trust region, so the coarse move keeps the agents' own bounds."""
        agents = lbx.shape[0]
        low = np.maximum.reduceat(lbx.reshape(agents, self.N, NU), self._block_starts, axis=1)
        high = np.minimum.reduceat(ubx.reshape(agents, self.N, NU), self._block_starts, axis=1)
        return low.ravel(), np.maximum(high, low).ravel()

"""Transport-agnostic CNMPC controller core: messages in, commands and statistics out.

A ROS (or any other) node shell feeds odometry and references into :class:`CnmpcController`
as they arrive and calls :meth:`CnmpcController.step` at the control rate. The core owns
everything between: input validation and counting, the latest state of each agent, the
delay predictor's queue of commands in flight, the solver and its fallback, and the
sliding-window solve statistics. It does no I/O and reads no clock of its own.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from cnmpc_fleet.spec.model import NmpcSpec
from cnmpc_node.model import NX, FloatArray, hover_input
from cnmpc_node.plan import Plan, shifted_plan
from cnmpc_node.predictor import DelayPredictor, SentInput
from cnmpc_node.progress import ProgressMonitor, ProgressSnapshot, Unjammer
from cnmpc_node.solver import NmpcSolver, Solution
from cnmpc_node.stats import SolveStats, StatsSnapshot
from cnmpc_node.validation import (
    Rejection,
    check_reference,
    check_stamp,
    check_state,
    reference_state,
)

STALE_AFTER = 0.5
"""Odometry older than this [s] at a step is not used (the onboard failsafe holds then)."""


@dataclass(frozen=True)
class StepResult:
    """Commands per agent id (roll, pitch, thrust), the solution behind them and the stats."""

    commands: dict[int, FloatArray]
    solution: Solution | None
    stats: StatsSnapshot
    missing: tuple[int, ...]
    """Agents without fresh odometry; when not empty no solve ran and the commands are the
    shifted previous plan (or hover)."""
    progress: ProgressSnapshot | None = None
    """Whether the agents still get closer to their references (None while holding)."""


class CnmpcController:
    """Control a fixed group of agents with one CNMPC."""

    def __init__(
        self,
        spec: NmpcSpec,
        agent_ids: Sequence[int],
        solver: str | None = None,
        stale_after: float = STALE_AFTER,
        use_stamps: bool = True,
        cold_start: str = "hover",
        warm_up: bool = True,
        wall_budget: bool = True,
    ) -> None:
        """``wall_budget`` False: no solve is cut by wall time (a stepped clock, see
        `cnmpc_node.sim_clock`); each runs to convergence or the iteration cap."""
        self.spec = spec
        self.agent_ids = tuple(agent_ids)
        self._index = {agent: i for i, agent in enumerate(self.agent_ids)}
        self.solver = NmpcSolver(spec, len(self.agent_ids), solver, cold_start)
        if not wall_budget:
            self.solver.time_budget = None
        if warm_up:
            self.solver.warm_up()
        self.predictor = DelayPredictor(self.solver.model)
        self.stats = SolveStats()
        self.progress = ProgressMonitor()
        self.unjammer: Unjammer | None = Unjammer()
        """Alternating height layers while stalled; None turns the remedy off."""
        self.stale_after = stale_after
        agents = len(self.agent_ids)
        self._states = np.zeros((agents, NX))
        self._stamps = np.full(agents, -np.inf)
        self._refs = np.full((agents, NX), np.nan)
        self._sent: deque[SentInput] = deque()
        self._last_command = np.tile(hover_input(self.solver.model.params), (agents, 1))
        self._hover = np.tile(hover_input(self.solver.model.params), (agents, 1))
        self._handover: Plan | None = None
        self._handover_time = 0.0
        self.delay = 0.0
        """Measured round trip [s]; the shell updates it from its delay probe."""
        self.uplink_share = 0.5
        """Share of the round trip spent before the controller (measurement age)."""
        self.use_stamps = use_stamps
        self.count_solve_time = False
        """When True, a command acts ``solve_time`` after its planned time (a shell that
        publishes when the solve ends, on a vehicle that applies what it receives): the
        solver re-checks its answer from where the agents will be then, and the predictor
        knows the previous command stayed on that much longer."""

    def update_odometry(self, agent_id: int, state: npt.ArrayLike, stamp: float) -> bool:
        """Store an agent's state (p, v, roll, pitch) measured at ``stamp``; False if rejected."""
        reason = self._agent_check(agent_id) or check_state(state)
        if reason is None and not np.isfinite(stamp):
            reason = Rejection.NON_FINITE
        if reason is not None:
            self.stats.reject(reason)
            return False
        i = self._index[agent_id]
        if stamp >= self._stamps[i]:
            self._states[i] = np.asarray(state, dtype=float)
            self._stamps[i] = stamp
        return True

    def odometry_stamps(self) -> list[float]:
        """Return the stamp of every agent's latest odometry (-inf for an agent without)."""
        return [float(stamp) for stamp in self._stamps]

    def update_reference(self, agent_id: int, reference: npt.ArrayLike) -> bool:
        """Set an agent's reference, a position (3) or a state (8); False if rejected."""
        reason = self._agent_check(agent_id) or check_reference(reference)
        if reason is not None:
            self.stats.reject(reason)
            return False
        self._refs[self._index[agent_id]] = reference_state(reference)
        return True

    def handover(self, plan: Plan, plan_time: float) -> None:
        """Accept the plan of the controller these agents came from (made at ``plan_time``).

        The next step warm-starts from it, shifted to that step's time, instead of starting
        cold: the first solve after a migration then costs about as much as any other. The
        input the plan applied last becomes the start of the input-rate cost.
        """
        self._handover = plan
        self._handover_time = plan_time

    def step(self, now: float) -> StepResult:
        """Solve for the commands to send at ``now`` and record the statistics."""
        missing = self._missing(now)
        if missing:
            return self._hold(now, missing)
        act_at = now + (1.0 - self.uplink_share) * max(self.delay, 0.0)
        x0 = self._predict(now, act_at)
        refs = self._references()
        solve_refs = refs
        if self.unjammer is not None:
            solve_refs = self.unjammer.references(
                now, refs, self._states[:, :3], self.progress.snapshot()
            )
        warm_start = self._take_handover(now, x0)
        late = None
        if self.count_solve_time:
            late = lambda elapsed: self._predict(now, act_at + elapsed)  # noqa: E731
        solution = self.solver.solve(x0, solve_refs, self._last_command, warm_start, late)
        self.stats.record(solution.solve_time, "deadline" in solution.status, solution.fallback)
        if self.count_solve_time:
            act_at += solution.solve_time
        self._send(solution.command, act_at, now)
        progress = self.progress.update(now, self._states[:, :3], refs[:, :3])
        return StepResult(
            self._commands(solution.command), solution, self.stats.snapshot(), (), progress
        )

    def _predict(self, now: float, act_at: float) -> FloatArray:
        """Predict every agent from its measurement to ``act_at`` (paper Eq. 4-5, improved).

        With ``use_stamps`` each agent starts at its own odometry stamp (exact when the
        stamps share the controller's clock); otherwise all start ``uplink_share * delay``
        before ``now``.
        """
        if not self.use_stamps:
            measured_at = np.full(len(self.agent_ids), now - self.uplink_share * self.delay)
        else:
            measured_at = self._stamps
        x0 = self._states.copy()
        for stamp in np.unique(measured_at):
            group = measured_at == stamp
            x0[group] = self.predictor.predict(
                self._states[group],
                float(stamp),
                act_at,
                [SentInput(s.apply_time, s.inputs[group]) for s in self._sent],
                self._hover[group],
            )
        return x0

    def _take_handover(self, now: float, x0: FloatArray) -> Plan | None:
        if self._handover is None:
            return None
        steps = round((now - self._handover_time) / self.spec.sampling_time)
        if 1 <= steps <= self._handover.horizon:
            self._last_command = self._handover.inputs[steps - 1].copy()
        plan = shifted_plan(self.solver.model, self._handover, x0, steps)
        self._handover = None
        return plan

    def _missing(self, now: float) -> tuple[int, ...]:
        stale = [
            agent
            for agent, stamp in zip(self.agent_ids, self._stamps, strict=True)
            if check_stamp(stamp, now, self.stale_after) is not None
        ]
        for _ in stale:
            self.stats.reject(Rejection.STALE)
        return tuple(stale)

    def _hold(self, now: float, missing: tuple[int, ...]) -> StepResult:
        """Send the fallback without solving: some agent's state is unknown."""
        solution = self.solver.fallback(self._states.copy(), "stale", 0, time.perf_counter())
        self.solver.last = solution
        self.stats.record(solution.solve_time, False, True)
        self._send(solution.command, now, now)
        return StepResult(
            self._commands(solution.command), solution, self.stats.snapshot(), missing
        )

    def _send(self, command: FloatArray, act_at: float, now: float) -> None:
        """Queue a command for the predictor and forget those that no prediction needs."""
        self._last_command = command.copy()
        self._sent.append(SentInput(act_at, command.copy()))
        horizon = now - max(self.delay, 0.0) - 2 * self.spec.sampling_time - self.stale_after
        while len(self._sent) > 1 and self._sent[1].apply_time < horizon:
            self._sent.popleft()

    def _references(self) -> FloatArray:
        """Return every agent's reference; one without a reference holds where it is."""
        hold = np.zeros_like(self._states)
        hold[:, :3] = self._states[:, :3]
        return np.where(np.isnan(self._refs), hold, self._refs)

    def _commands(self, command: FloatArray) -> dict[int, FloatArray]:
        return {agent: command[i].copy() for i, agent in enumerate(self.agent_ids)}

    def _agent_check(self, agent_id: int) -> Rejection | None:
        return None if agent_id in self._index else Rejection.UNKNOWN_AGENT

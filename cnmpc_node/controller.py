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
from cnmpc_node.contingency import FlownPlan, with_stop
from cnmpc_node.model import NX, FloatArray, NumericModel, hover_input
from cnmpc_node.plan import Plan, brake_plan, rollout_plan, shifted_plan
from cnmpc_node.predictor import DelayPredictor, SentInput
from cnmpc_node.progress import ProgressMonitor, ProgressSnapshot, Unjammer
from cnmpc_node.solver import Backend, NmpcSolver, Solution
from cnmpc_node.stats import SolveStats, StatsSnapshot
from cnmpc_node.validation import (
    Rejection,
    check_reference,
    check_stamp,
    check_state,
    reference_state,
)

TICK_SPACING_LIMITS = (0.2, 5.0)
"""Late-safe mode: the spacing of ticks on the controller's clock, as measured between the
last two, is kept within these multiples of ``samplingTime`` (a shell ticking on the wall
clock while its clock is the simulation's sees another spacing when the simulation runs
slower or faster than real time)."""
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
    late: bool = False
    """Late-safe mode: no answer was ready for this tick; the commands continue the plan
    the agents fly (:mod:`cnmpc_node.contingency`)."""


@dataclass(frozen=True)
class SolveRequest:
    """One late-safe solve, prepared on the control thread for the tick after ``now``."""

    tick: float
    """The expected time [s] of the tick whose commands the solve computes."""
    index: int
    """The count of ticks published before the request: its answer is on time at the next."""
    acts_at: float
    """When the answer's first input acts on the vehicles [s]."""
    x0: FloatArray
    refs: FloatArray
    u_prev: FloatArray
    warm_start: Plan | None


@dataclass(frozen=True)
class Answer:
    """A finished late-safe solve: what was asked and what came back."""

    request: SolveRequest
    solution: Solution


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
        late_safe: bool = False,
        wall_budget: bool = True,
        backend: Backend | None = None,
    ) -> None:
        """``late_safe`` selects the late-safe mode: a solve started at one tick computes
        the commands of the next tick, and a tick without a ready answer sends the next
        inputs of the plan the agents fly, whatever the solver does (:meth:`request`,
        :meth:`solve`, :meth:`publish_tick`). Without it, :meth:`step` solves for now and
        its answer is sent as soon as it is ready (lockstep benchmarks).

        ``wall_budget`` False: no solve is cut by wall time (a stepped clock, see
        `cnmpc_node.sim_clock`); each runs to convergence or the iteration cap.

        ``backend``: a built solver backend of this size to use instead of the process's
        cached one (:class:`cnmpc_node.solver.NmpcSolver`)."""
        self.spec = spec
        self.agent_ids = tuple(agent_ids)
        self._index = {agent: i for i, agent in enumerate(self.agent_ids)}
        self.solver = NmpcSolver(spec, len(self.agent_ids), solver, cold_start, backend)
        if not wall_budget:
            self.solver.time_budget = None
        if warm_up:
            self.solver.warm_up()
        self._model = NumericModel(self.solver.model.params, spec.sampling_time)
        """The control thread's own model (a solve may run at the same time in a worker)."""
        self.predictor = DelayPredictor(self._model)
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
        self.late_safe = late_safe
        self._flown: FlownPlan | None = None
        """Late-safe mode: the checked plan the agents fly, on its own time grid."""
        self._ticks = 0
        self._last_tick: float | None = None
        self._tick_spacing = spec.sampling_time
        self.late_ticks = 0
        """Late-safe mode: ticks at which no answer was ready (the flown plan continued)."""
        self.rejected_answers = 0
        """Late-safe mode: on-time answers not flown because, rolled out from the latest
        measurement with their stopping tail, some pair came closer than required."""
        self.brakes = 0
        """Late-safe mode: ticks at which the flown plan was no longer safe from the latest
        measurement and a braking plan replaced it."""
        if warm_up:
            self._warm_up_control()

    def _warm_up_control(self) -> None:
        """Build now what the control thread would otherwise build at its first ticks.

        The solver's warm-up covers the solve. The tick path has its own lazy pieces: the
        control thread's model (its compiled N- and 2N-step rollouts are loaded and keyed,
        about 9 ms, the predictor's step mapped per group of agents sharing a stamp) and
        numpy's ``unique``, whose first call imports ``numpy.ma`` (about 10 ms). Paid at
        the first tick after a start or a migration, they delayed its command. This runs
        them on a dummy hover line, before the controller is handed its agents, and keeps
        no state.
        """
        agents, dt = len(self.agent_ids), self.spec.sampling_time
        x0 = np.zeros((agents, NX))
        x0[:, 0] = 2.0 * np.arange(agents)
        x0[:, 2] = 1.0
        np.unique(np.zeros(agents))
        for size in range(1, agents + 1):
            self._model.advance(x0[:size], self._hover[:size], 0.5 * dt)
        hover = np.repeat(self._hover[None], self.spec.horizon, axis=0)
        plan = rollout_plan(self._model, x0, hover)
        flown = FlownPlan(with_stop(plan, self._brake(plan.states[-1])), 0.0, dt)
        flown.continued(self._model, x0, dt, self.spec.horizon)
        flown.input_at(dt, self._model)
        self.solver.worst_margin(flown.plan)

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
        if self.late_safe:
            raise RuntimeError("a late-safe controller steps with request/solve/publish_tick")
        missing = self._missing(now)
        if missing:
            return self._hold(now, missing)
        act_at = now + (1.0 - self.uplink_share) * max(self.delay, 0.0)
        x0 = self._predict(now, act_at)
        refs = self._references()
        warm_start = self._take_handover(now, x0)
        solve_refs = self._solve_refs(now, refs)
        solution = self.solver.solve(x0, solve_refs, self._last_command, warm_start)
        self.stats.record(solution.solve_time, "deadline" in solution.status, solution.fallback)
        self._send(solution.command, act_at, now)
        progress = self.progress.update(now, self._states[:, :3], refs[:, :3])
        return StepResult(
            self._commands(solution.command), solution, self.stats.snapshot(), (), progress
        )

    @property
    def flown(self) -> FlownPlan | None:
        """Late-safe mode: the plan the agents fly (None before the first answer)."""
        return self._flown

    def request(self, now: float) -> SolveRequest | None:
        """Prepare the solve for the tick after ``now`` (late-safe mode, control thread).

        Call it after :meth:`publish_tick` of ``now``: the command sent at ``now`` acts
        until the answer does, and the prediction starts the answer where that command has
        taken the agents. Returns None while some agent's odometry is stale (no solve: the
        flown plan continues).
        """
        if any(check_stamp(s, now, self.stale_after) is not None for s in self._stamps):
            return None
        tick = now + self._tick_spacing
        acts_at = tick + (1.0 - self.uplink_share) * max(self.delay, 0.0)
        x0 = self._predict(now, acts_at)
        warm_start = self._take_handover(tick, x0)
        if warm_start is None and self._flown is not None:
            warm_start = self._flown.continued(self._model, x0, acts_at, self.spec.horizon)
        refs = self._solve_refs(now, self._references())
        return SolveRequest(
            tick, self._ticks, acts_at, x0, refs, self._last_command.copy(), warm_start
        )

    def solve(self, request: SolveRequest) -> Answer:
        """Run a prepared solve (late-safe mode; any thread: it touches only the solver)."""
        solution = self.solver.solve(request.x0, request.refs, request.u_prev, request.warm_start)
        return Answer(request, solution)

    def publish_tick(self, now: float, answer: Answer | None, solving: bool) -> StepResult:
        """Return the commands to send at the tick ``now`` (late-safe mode, control thread).

        ``answer`` is the solve that finished since the last tick (None if none did);
        ``solving`` says whether one is still running. An answer requested at the previous
        tick is on time; one requested earlier is late and only counted. The commands are
        the flown plan's inputs for now. Each tick first re-checks from the latest
        measurement, predicted to when this tick's command acts, so that a plant that is
        not the model (or a wrong start) is caught within a period:

        1. an on-time answer, rolled out from there and followed by its stopping tail,
           becomes the flown plan if every pair keeps the required clearance along it;
        2. else the flown plan's rest, rolled out from there, is kept if it keeps it;
        3. else a braking plan from there (feedback on the measured state) replaces it
           when its margin is no worse.

        Before the first answer nothing is sent (the agents keep what they had: their
        previous controller or the ground). With stale odometry the flown plan continues
        unchecked.
        """
        missing = self._missing(now)
        period = self.spec.sampling_time
        if self._last_tick is not None:
            low, high = TICK_SPACING_LIMITS
            self._tick_spacing = min(max(now - self._last_tick, low * period), high * period)
        self._last_tick = now
        self._ticks += 1
        act_at = now + (1.0 - self.uplink_share) * max(self.delay, 0.0)
        x_act = None if missing else self._predict(now, act_at)
        solution = None
        if answer is not None:
            on_time = answer.request.index == self._ticks - 1
            found = answer.solution
            adopted = on_time and self._adopt(found, x_act, act_at)
            self.rejected_answers += int(on_time and not adopted)
            self.stats.record(
                found.solve_time,
                not on_time or "deadline" in found.status,
                found.fallback or (on_time and not adopted),
            )
            solution = found if adopted else None
        if solution is None and self._flown is not None and x_act is not None:
            self._recheck(x_act, act_at)
        late = solution is None and (solving or answer is not None)
        self.late_ticks += int(late)
        commands: dict[int, FloatArray] = {}
        if self._flown is not None:
            command = self._flown.input_at(act_at, self._model)
            self._send(command, act_at, now)
            commands = self._commands(command)
        progress = None
        if not missing:
            refs = self._references()
            progress = self.progress.update(now, self._states[:, :3], refs[:, :3])
        return StepResult(commands, solution, self.stats.snapshot(), missing, progress, late)

    def _adopt(self, found: Solution, x_act: FloatArray | None, act_at: float) -> bool:
        """Make ``found`` (followed by its stopping tail) the flown plan if it is safe."""
        plan = found.as_plan()
        if x_act is not None:
            plan = rollout_plan(self._model, x_act, plan.inputs)
        flown = with_stop(plan, self._brake(plan.states[-1]))
        if self._flown is not None and self.solver.worst_margin(flown) < 0.0:
            return False
        self._flown = FlownPlan(flown, act_at, self.spec.sampling_time)
        return True

    def _recheck(self, x_act: FloatArray, act_at: float) -> None:
        """Keep the flown plan if its rest is safe from ``x_act``, else brake from there."""
        assert self._flown is not None
        rest = self._flown.rest(self._model, x_act, act_at)
        margin = self.solver.worst_margin(rest)
        if margin >= 0.0:
            return
        stop = self._brake(x_act)
        if self.solver.worst_margin(stop) >= margin:
            self._flown = FlownPlan(stop, act_at, self.spec.sampling_time)
            self.brakes += 1

    def _brake(self, x0: FloatArray) -> Plan:
        m = self.spec.model
        lower, upper = self.solver.u_lower, self.solver.u_upper
        return brake_plan(
            self._model, x0, self.spec.horizon, lower, upper, m.roll_gain, m.pitch_gain
        )

    def _solve_refs(self, now: float, refs: FloatArray) -> FloatArray:
        if self.unjammer is None:
            return refs
        return self.unjammer.references(now, refs, self._states[:, :3], self.progress.snapshot())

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

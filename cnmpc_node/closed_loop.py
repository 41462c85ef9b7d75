"""Closed-loop simulation with the prediction model as the plant (tests and benchmarks).

The plant is integrated at a fine step (100 Hz by default) between controller samples, so
the separation between agents is checked along the flown paths and not only at the samples
the controller constrains. An optional round-trip delay is split into an uplink (the
odometry the controller sees is that old) and a downlink (commands act that much later).
"""

from __future__ import annotations

import gc
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from cnmpc_fleet.spec.model import NmpcSpec
from cnmpc_node.controller import Answer, CnmpcController
from cnmpc_node.model import NX, POSITION, FloatArray, ModelParameters, NumericModel, hover_input
from cnmpc_node.plan import Plan
from cnmpc_node.separation import min_pair_distance
from cnmpc_node.solver import Backend, Solution, build_backend

ALTITUDE = 1.5
"""Flight altitude [m] of the scenarios."""
SPACING = 1.6
"""Distance [m] between neighbouring agents at the start of a scenario."""
JITTER = 0.05
"""Largest horizontal offset [m] of each start and goal from the exact pattern. Exactly
symmetric head-on swaps are saddle points where the exact formulation cannot pick a side
(IPOPT then hits its iteration cap every step); real agents are never exactly aligned."""


@dataclass(frozen=True)
class Scenario:
    """Start and goal positions (agents, 3) of a manoeuvre."""

    name: str
    start: FloatArray
    goals: FloatArray

    @property
    def agents(self) -> int:
        return int(self.start.shape[0])


def _jittered(name: str, start: FloatArray, goals: FloatArray, jitter: float) -> Scenario:
    """Offset starts and goals horizontally by up to ``jitter`` (seeded: runs repeat)."""
    rng = np.random.default_rng(len(start))
    offsets = rng.uniform(-jitter, jitter, size=(2, *start.shape)) * np.array([1.0, 1.0, 0.0])
    return Scenario(name, start + offsets[0], goals + offsets[1])


def circle_swap(agents: int, spacing: float = SPACING, jitter: float = JITTER) -> Scenario:
    """Agents on a circle fly to the opposite point: every path crosses the centre."""
    radius = max(1.5, spacing / (2.0 * math.sin(math.pi / agents))) if agents > 1 else 1.5
    angle = 2.0 * math.pi * np.arange(agents) / agents
    start = np.stack([radius * np.cos(angle), radius * np.sin(angle), np.full(agents, ALTITUDE)], 1)
    goals = start * np.array([-1.0, -1.0, 1.0])
    return _jittered(f"circle-swap-{agents}", start, goals, jitter)


def line_swap(
    agents: int, spacing: float = SPACING, gap: float = 4.0, jitter: float = JITTER
) -> Scenario:
    """Two facing lines swap sides through each other, agents head-on in pairs."""
    front = (agents + 1) // 2
    x = spacing * (np.arange(front) - (front - 1) / 2)
    side_a = np.stack([x, np.full(front, -gap / 2), np.full(front, ALTITUDE)], 1)
    side_b = side_a[: agents - front] * np.array([1.0, -1.0, 1.0])
    start = np.concatenate([side_a, side_b])
    goals = start * np.array([1.0, -1.0, 1.0])
    return _jittered(f"line-swap-{agents}", start, goals, jitter)


SCENARIOS: dict[str, Callable[[int], Scenario]] = {"circle": circle_swap, "lines": line_swap}


@dataclass
class ClosedLoopResult:
    """What a closed-loop run measured; times in seconds, distances in metres."""

    scenario: str
    solver: str
    solve_times: list[float] = field(default_factory=list)
    cpu_times: list[float] = field(default_factory=list)
    """CPU seconds of each solve, in the order of ``solve_times`` (wall)."""
    iterations: list[int] = field(default_factory=list)
    statuses: list[str] = field(default_factory=list)
    fallbacks: int = 0
    deadline_misses: int = 0
    min_separation: float = math.inf
    final_error: float = math.inf
    reach_time: float | None = None
    positions: list[FloatArray] = field(default_factory=list)
    build_time: float = 0.0
    stalls: int = 0
    """Times the controller reported no progress for its window (a jam)."""
    late_ticks: int = 0
    """Late-safe runs: ticks without a ready answer (the flown plan continued)."""
    migrations: list[tuple[int, float, float]] = field(default_factory=list)
    """Lockstep runs with ``migrations``: per hand-over (step, wall s, CPU s) of the first
    solve of the controller that took over; the first entry is the run's own first solve
    when the run started from a hand-over."""


class Plant:
    """The model integrated at a fine step, with commands acting after a downlink delay."""

    def __init__(self, spec: NmpcSpec, start: FloatArray, rate: float) -> None:
        params = ModelParameters.from_spec(spec)
        self.model = NumericModel(params, 1.0 / rate)
        self.dt = 1.0 / rate
        self.x = np.zeros((start.shape[0], NX))
        self.x[:, POSITION] = start
        self.u = np.tile(hover_input(params), (start.shape[0], 1))
        self.t = 0.0
        self._pending: list[tuple[float, FloatArray]] = []
        self.history: list[tuple[float, FloatArray]] = [(0.0, self.x.copy())]

    def command(self, apply_at: float, u: FloatArray) -> None:
        """Queue inputs (agents, 3) that take effect at ``apply_at``."""
        self._pending.append((apply_at, u.copy()))

    def queued_or_flown(self) -> FloatArray:
        """The inputs the agents will fly once every queued command acted (a lost command
        changes nothing for its agent)."""
        return (self._pending[-1][1] if self._pending else self.u).copy()

    def advance(self, until: float) -> float:
        """Integrate to ``until``; return the smallest pairwise distance seen on the way."""
        closest = math.inf
        while self.t < until - 1e-9:
            due = [p for p in self._pending if p[0] <= self.t + 1e-9]
            if due:
                self.u = due[-1][1]
                self._pending = [p for p in self._pending if p[0] > self.t + 1e-9]
            self.x = self.model.step(self.x, self.u)
            self.t += self.dt
            self.history.append((self.t, self.x.copy()))
            closest = min(closest, min_pair_distance(self.x[:, POSITION]))
        return closest

    def measured(self, age: float) -> tuple[float, FloatArray]:
        """Return the latest stored state that is at least ``age`` old, with its time."""
        cutoff = self.t - age + 1e-9
        for stamp, state in reversed(self.history):
            if stamp <= cutoff:
                return stamp, state
        return self.history[0]


def simulate(
    spec: NmpcSpec,
    scenario: Scenario,
    steps: int,
    solver: str | None = None,
    delay: float = 0.0,
    plant_rate: float = 100.0,
    reach_tolerance: float = 0.1,
    cold_start: str = "hover",
    handover: Plan | None = None,
    stop_after_arrival: float | None = None,
    paced: bool = False,
    late_safe: bool = False,
    stall: Callable[[int], float] | None = None,
    on_loop: Callable[[], None] | None = None,
    loss: float = 0.0,
    migrations: Sequence[int] = (),
) -> ClosedLoopResult:
    """Fly ``scenario`` for ``steps`` control periods with a :class:`CnmpcController`.

    ``handover`` is a plan made at time 0 by another controller (as after a migration);
    without it the first solve starts cold. With ``stop_after_arrival`` [s] the run ends
    that long after every agent first came within ``reach_tolerance`` of its goal.
    ``paced`` waits out each period on the wall clock, as a deployed controller does: under
    a CPU quota only that measures what the quota does to a controller (back-to-back solves
    would exhaust it and stall).

    Without ``late_safe`` the run is lockstep: each solve's answer acts at its period as if
    it took no time. With it the controller runs as ``fleet cnmpc`` does
    (:class:`cnmpc_node.node.CnmpcNode`): ticks on time, the solve in a worker, an answer
    acting at the tick after the one its solve started at if it is ready by then, and the
    flown plan continuing at every tick it is not. A solve takes its measured wall time plus
    ``stall(k)`` seconds for the ``k``-th solve (a solver starved or descheduled that long);
    the next solve starts at the first tick after the previous one ended.
    Without ``late_safe`` but with ``stall``, the shell is the one ``fleet cnmpc`` had before
    late-safe mode: the solve runs inline at its tick, so the ``k``-th solve's commands act
    ``stall(k)`` seconds late (the measured solve time is left out: stepped, whatever the
    machine) and the ticks it overran are skipped, the agents flying its commands meanwhile.
    ``on_loop`` is called once the controller is built, right before the first period.
    ``loss`` drops each agent's odometry on the uplink and each agent's command on the
    downlink with that probability (seeded, so runs repeat); a lost command leaves the agent
    on the inputs it flies, as the onboard shell keeps its last valid command.

    ``migrations`` (lockstep runs only) are steps at which the agents are also handed over,
    as in a migration, to a new controller: built and warmed up like a new pod's, on a
    solver backend of its own (built once per run, reset by each warm-up), given the plan
    of the run's controller and the same odometry and goals. Its first solve is timed in
    wall and CPU time (``result.migrations``) and the controller is dropped: the run's
    controller, solves and commands stay exactly as without it.
    """
    if migrations and late_safe:
        raise ValueError("migrations are measured in lockstep runs only")
    rng = np.random.default_rng(13)
    ids = list(range(1, scenario.agents + 1))
    built = time.perf_counter()
    controller = CnmpcController(spec, ids, solver, cold_start=cold_start, late_safe=late_safe)
    result = ClosedLoopResult(scenario.name, controller.solver.name)
    result.build_time = time.perf_counter() - built
    controller.delay = delay
    if handover is not None:
        controller.handover(handover, 0.0)
    migrate = _Migrations(spec, ids, solver, cold_start, scenario, delay, migrations)
    plant = Plant(spec, scenario.start, plant_rate)
    for agent, goal in zip(ids, scenario.goals, strict=True):
        controller.update_reference(agent, goal)
    dt = spec.sampling_time
    if on_loop is not None:
        on_loop()
    started = time.perf_counter()
    worker = _Worker(controller, stall)
    solves, busy_until, late = 0, -math.inf, 0.0
    solved_at = 0.0
    for k in range(steps):
        if paced:
            time.sleep(max(started + k * dt - time.perf_counter(), 0.0))
        now = k * dt
        stamp, state = plant.measured(delay / 2)
        for i, agent in enumerate(ids):
            if loss == 0.0 or rng.random() >= loss:
                controller.update_odometry(agent, state[i], stamp)
        if late_safe:
            answer = worker.finished(now)
            step = controller.publish_tick(now, answer, worker.busy(now))
            if answer is not None:
                _record_solution(result, answer.solution)
            if not worker.busy(now):
                worker.start(now)
        elif now < busy_until - 1e-9:
            step = None  # the inline solve of an earlier tick still runs
        else:
            if k in migrate.steps and controller.solver.last is not None:
                migrate.measure(
                    result, k, controller.solver.last.as_plan(), solved_at, state, stamp
                )
            step = controller.step(now)
            assert step.solution is not None
            _record_solution(result, step.solution)
            if k == 0 and handover is not None and migrations:
                first = step.solution
                result.migrations.append((0, first.solve_time, first.cpu_time))
            solved_at = now
            late = stall(solves) if stall is not None else 0.0
            solves += 1
            busy_until = now + max(late, 0.0)
        if step is not None and step.commands:
            inputs = np.stack([step.commands[a] for a in ids])
            if loss > 0.0:
                kept = rng.random(len(ids)) >= loss
                inputs = np.where(kept[:, None], inputs, plant.queued_or_flown())
            plant.command(now + late + delay / 2, inputs)
        result.min_separation = min(result.min_separation, plant.advance(now + dt))
        result.positions.append(plant.x[:, POSITION].copy())
        error = float(np.max(np.linalg.norm(plant.x[:, POSITION] - scenario.goals, axis=1)))
        if result.reach_time is None and error < reach_tolerance:
            result.reach_time = (k + 1) * dt
        result.final_error = error
        result.stalls = controller.progress.stalls
        if (
            stop_after_arrival is not None
            and result.reach_time is not None
            and (k + 1) * dt >= result.reach_time + stop_after_arrival
        ):
            break
    result.late_ticks = controller.late_ticks
    return result


class _Worker:
    """The late-safe shell's solver thread, in simulated time: a solve started at a tick
    runs to completion right away and its answer is handed over at the first tick at or
    after its end: its measured wall time (solve and stopping tail) plus the stall."""

    def __init__(self, controller: CnmpcController, stall: Callable[[int], float] | None):
        self.controller = controller
        self.stall = stall
        self.solves = 0
        self._answer: Answer | None = None
        self._ready_at = -math.inf

    def busy(self, now: float) -> bool:
        return self._answer is not None and self._ready_at > now + 1e-9

    def finished(self, now: float) -> Answer | None:
        if self._answer is None or self.busy(now):
            return None
        answer, self._answer = self._answer, None
        return answer

    def start(self, now: float) -> None:
        request = self.controller.request(now)
        if request is None:
            return
        began = time.perf_counter()
        answer = self.controller.solve(request)
        took = time.perf_counter() - began
        extra = self.stall(self.solves) if self.stall is not None else 0.0
        self.solves += 1
        self._answer = answer
        self._ready_at = now + took + max(extra, 0.0)


class _Migrations:
    """The new controllers of a run's hand-overs (``simulate``'s ``migrations``)."""

    def __init__(
        self,
        spec: NmpcSpec,
        ids: list[int],
        solver: str | None,
        cold_start: str,
        scenario: Scenario,
        delay: float,
        steps: Sequence[int],
    ) -> None:
        self.steps = frozenset(steps)
        self.spec, self.ids, self.solver = spec, ids, solver
        self.cold_start, self.scenario, self.delay = cold_start, scenario, delay
        self.backend: Backend | None = None
        if self.steps:
            self.backend = build_backend(spec, len(ids), solver or spec.solver)

    def measure(
        self,
        result: ClosedLoopResult,
        k: int,
        plan: Plan,
        plan_time: float,
        state: FloatArray,
        stamp: float,
    ) -> None:
        """Hand the agents over to a new controller at step ``k`` and time its first solve."""
        taken = CnmpcController(
            self.spec, self.ids, self.solver, cold_start=self.cold_start, backend=self.backend
        )
        taken.delay = self.delay
        taken.handover(plan, plan_time)
        for i, (agent, goal) in enumerate(zip(self.ids, self.scenario.goals, strict=True)):
            taken.update_reference(agent, goal)
            taken.update_odometry(agent, state[i], stamp)
        solution = taken.step(k * self.spec.sampling_time).solution
        assert solution is not None
        result.migrations.append((k, solution.solve_time, solution.cpu_time))
        del taken
        gc.collect()


def _record_solution(result: ClosedLoopResult, solution: Solution) -> None:
    _record(
        result,
        solution.solve_time,
        solution.iterations,
        solution.status,
        solution.fallback,
    )
    result.cpu_times.append(solution.cpu_time)


def _record(
    result: ClosedLoopResult, solve_time: float, iterations: int, status: str, fallback: bool
) -> None:
    result.solve_times.append(solve_time)
    result.iterations.append(iterations)
    result.statuses.append(status)
    result.fallbacks += int(fallback)
    result.deadline_misses += int("deadline" in status)

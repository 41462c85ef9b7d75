"""The CNMPC ROS 2 node: a thin shell that feeds the controller core and publishes commands.

The agents' inputs are polled subscriptions taken at each tick (callbacks that only queue with
``use_sim_time``); the control loop drains them, steps the core once per
``samplingTime`` on a steady clock, publishes one command per agent, and publishes the
solve statistics on ``/fleet/controller_status`` once a second. With ``use_sim_time`` the
loop steps on the odometry instead (`cnmpc_node.sim_clock`): once per control tick of the
simulation's clock, at the odometry's stamp, with no wall-clock solve budget and no delay
compensation (a stepped simulation flies each command from the tick it answers).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import deque
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

from cnmpc_fleet.command_auth import sign
from cnmpc_fleet.contracts import CONTROLLER_STATUS_TOPIC, agent_topic, instance_controller_id
from cnmpc_fleet.http.probes import histogram_lines, metric_lines
from cnmpc_fleet.ros import PolledSubscription, Publisher, Transport, topics
from cnmpc_fleet.ros.fleet_msgs import AttitudeThrustCommand, ControllerStatus, LinkState
from cnmpc_fleet.ros.msgs import Header, MultiDOFJointTrajectory, Odometry, Time
from cnmpc_node import native
from cnmpc_node.controller import Answer, CnmpcController, StepResult
from cnmpc_node.predictor import MAX_DELAY
from cnmpc_node.ros_messages import (
    command_message,
    reference_from_trajectory,
    state_from_odometry,
    time_from_seconds,
)
from cnmpc_node.sim_clock import due_tick
from cnmpc_node.stats import BUCKETS, WINDOW, MissReport
from cnmpc_node.validation import Rejection

LOG = logging.getLogger("cnmpc_node")
STATUS_PERIOD = 1.0
"""Seconds between ControllerStatus messages."""
QOS_OF = {
    "odometry": topics.STREAM_SUBSCRIBER,
    "reference": topics.REFERENCE_QOS,
    "link": topics.STREAM_SUBSCRIBER,
}
READY_LOST_AFTER = 5
"""Consecutive steps without a valid solution after which ``/readyz`` turns false."""
QUIET_TICKS = 10
"""Valid ticks a `fleet cnmpc` controller solves before it publishes (and is ready): 1 s at
the default period. In the full cluster run of 11:20 UTC the one late tick of the 4 -> 7
migration (3 missed cycles) came 0.2 s after the new controller took its agents over."""


@dataclass(frozen=True)
class NodeIdentity:
    """Who this controller is in the fleet's assignment."""

    controller: str
    agents: tuple[int, ...]
    generation: int
    instance: str = ""
    """This instance of a replicated controller (``spec.replicas > 1``); its commands carry
    ``<controller>#<instance>``, so the proxy can forward one instance at a time."""

    @property
    def command_controller_id(self) -> str:
        """The ``controller_id`` of this instance's commands."""
        return instance_controller_id(self.controller, self.instance)


class CnmpcNode:
    """Wire one :class:`CnmpcController` to ROS topics; call :meth:`run` to control."""

    def __init__(
        self,
        identity: NodeIdentity,
        transport: Transport,
        controller: CnmpcController,
        clock: Callable[[], float] = time.time,
        command_key: bytes | None = None,
        use_sim_time: bool = False,
        quiet_ticks: int = 0,
    ) -> None:
        """``command_key``: sign every command with the fleet's command key (the proxy
        forwards only verified commands when it has the key, `cnmpc_fleet.command_auth`).

        ``quiet_ticks``: publish nothing (and stay unready) until that many ticks had a valid
        solution. A new controller's first solves on real states are its heaviest (the plan
        still converging, 3-4x the median) and its pod's CPU quota is still full of its start;
        the proxy hands an agent over on its new owner's first command and the operator
        retires the old pod once the new one is ready, so the old controller flies the agents
        through this transient instead of the new one's late ticks (`QUIET_TICKS`).

        ``use_sim_time``: :meth:`run` steps on the odometry stamps (see the module doc); the
        controller should then have been built with ``wall_budget=False``."""
        self.identity, self.transport, self.controller = identity, transport, controller
        self.clock = clock
        self.use_sim_time = use_sim_time
        self._arrived = threading.Event()
        """set by every callback, so that the stepped loop wakes when odometry arrives"""
        self._last_tick: int | None = None
        """the control tick of the simulation's clock stepped last (``use_sim_time``)"""
        self.command_key = command_key
        self.inbox: deque[tuple[str, int, Any]] = deque()
        self._polled: list[tuple[str, int, PolledSubscription[Any]]] = []
        """(leaf, agent, subscription) of the inputs `drain` takes (on the wall clock)"""
        self.ready = False
        """True from a valid solution until ``READY_LOST_AFTER`` steps in a row without one."""
        self._invalid_steps = 0
        if quiet_ticks < 0:
            raise ValueError(f"quiet_ticks must be >= 0, got {quiet_ticks}")
        self._quiet_left = quiet_ticks
        """valid ticks still to go before the first command is published"""
        self.last_tick = 0.0
        self.commands_published = 0
        self.overruns = 0
        self._sequence = int(clock() * 1e6)
        """Per-controller command sequence, from the wall clock in microseconds so that a
        restarted controller still counts upwards (the proxy refuses a sequence it saw)."""
        self._odometry_stamps: dict[int, Time] = {}
        self._yaw: dict[int, float] = dict.fromkeys(identity.agents, 0.0)
        self._round_trips: dict[int, float] = {}
        """Latest measured round trip per agent; the predictor compensates the largest."""
        self._publishers: dict[int, Publisher[AttitudeThrustCommand]] = {}
        self._status: Publisher[ControllerStatus] | None = None
        self._stop = threading.Event()
        self._miss_report = MissReport()
        self._worker: ThreadPoolExecutor | None = None
        """Late-safe controllers: the solver thread while :meth:`run` runs."""
        self._solving: Future[Answer] | None = None
        self._answer: Answer | None = None
        """A solve made in :meth:`tick` itself (no worker), sent at the next tick."""

    def start(self) -> None:
        """Create the publishers and subscriptions of every agent.

        On the wall clock the agents' inputs are polled subscriptions, taken once per tick
        in `drain`: the loop reads them only then, and a 50 Hz odometry stream through the
        executor's callbacks cost the node several times its take (`cnmpc_fleet.ros.transport`).
        With ``use_sim_time`` they are callbacks, because the loop wakes on their arrival."""
        for agent in self.identity.agents:
            self._publishers[agent] = self.transport.publisher(
                agent_topic(agent, "command"), AttitudeThrustCommand, topics.STREAM_PUBLISHER
            )
            for leaf, kind in (
                ("odometry", Odometry),
                ("reference", MultiDOFJointTrajectory),
                ("link", LinkState),
            ):
                topic = agent_topic(agent, leaf)
                if self.use_sim_time:
                    self.transport.subscribe(topic, kind, self._queue(leaf, agent), QOS_OF[leaf])
                else:
                    polled = self.transport.subscribe_polled(topic, kind, QOS_OF[leaf])
                    self._polled.append((leaf, agent, polled))
        self._status = self.transport.publisher(
            CONTROLLER_STATUS_TOPIC, ControllerStatus, topics.STATUS_QOS
        )

    def _queue(self, leaf: str, agent: int) -> Callable[[Any], None]:
        def queue(msg: Any) -> None:
            self.inbox.append((leaf, agent, msg))
            self._arrived.set()

        return queue

    def drain(self) -> None:
        """Hand every queued and polled message to the core (on the control thread)."""
        for leaf, agent, polled in self._polled:
            self.inbox.extend((leaf, agent, msg) for msg in polled.take())
        while self.inbox:
            leaf, agent, msg = self.inbox.popleft()
            if leaf == "odometry":
                state, stamp, yaw = state_from_odometry(msg)
                if self.controller.update_odometry(agent, state, stamp):
                    self._odometry_stamps[agent] = msg.header.stamp
                    self._yaw[agent] = yaw
            elif leaf == "reference":
                reference = reference_from_trajectory(msg)
                if reference is not None:
                    self.controller.update_reference(agent, reference)
            elif leaf == "link" and not self.use_sim_time and not math.isnan(msg.round_trip):
                if 0.0 <= msg.round_trip <= MAX_DELAY:
                    self._round_trips[agent] = msg.round_trip
                    self.controller.delay = max(self._round_trips.values())
                else:
                    self.controller.stats.reject(Rejection.OUT_OF_BOUNDS)

    def tick(self, now: float | None = None) -> StepResult:
        """Run one control step at ``now`` (default: the node's clock) and publish its
        commands.

        A late-safe controller (``fleet cnmpc`` builds one) first sends this tick's commands
        (the answer made for it, or the flown plan's next inputs), then starts the solve for
        the next tick: in the worker thread while :meth:`run` runs on the wall clock, else
        right here (stepped tests, and :meth:`run_on_odometry`: the simulation waits for
        this tick's commands, not for the next solve), its answer going out at the next call.
        """
        self.drain()
        if now is None:
            now = self.clock()
        speak = self._quiet_left == 0
        if not self.controller.late_safe:
            result = self.controller.step(now)
            if speak:
                self._publish(result, now)
        else:
            answer, solving = self._collect()
            result = self.controller.publish_tick(now, answer, solving)
            if speak:
                self._publish(result, now)
            if not solving:
                self._start_solve(now)
        solution = result.solution
        valid = solution is not None and solution.success and not result.missing
        if valid and not speak:
            self._quiet_left -= 1
        self._invalid_steps = 0 if valid else self._invalid_steps + 1
        ready = speak and (valid or (self.ready and self._invalid_steps < READY_LOST_AFTER))
        if ready != self.ready:
            LOG.info(
                "%s %s",
                self.identity.controller,
                "ready: a valid solution"
                if ready
                else f"not ready: no valid solution for {self._invalid_steps} steps",
            )
        self.ready = ready
        self.last_tick = time.monotonic()
        self._report_misses(result)
        return result

    def _publish(self, result: StepResult, now: float) -> None:
        bounds = self.controller.spec.input_bounds
        for agent, command in result.commands.items():
            self._sequence += 1
            msg = command_message(
                agent_id=agent,
                controller=self.identity.command_controller_id,
                generation=self.identity.generation,
                sequence=self._sequence,
                now=now,
                odometry_stamp=self._odometry_stamps.get(agent, Time()),
                command=command,
                yaw=self._yaw[agent],
                yaw_rate_max=bounds.yaw_rate_max,
            )
            if self.command_key is not None:
                sign(self.command_key, msg)
            self._publishers[agent].publish(msg)
            self.commands_published += 1

    def _collect(self) -> tuple[Answer | None, bool]:
        """Return the finished solve's answer (if any) and whether one is still running."""
        if self._solving is None:
            answer, self._answer = self._answer, None
            return answer, False
        if not self._solving.done():
            return None, True
        future, self._solving = self._solving, None
        try:
            return future.result(), False
        except Exception:
            LOG.exception("%s: solve failed; the flown plan continues", self.identity.controller)
            return None, False

    def _start_solve(self, now: float) -> None:
        request = self.controller.request(now)
        if request is None:
            return
        if self._worker is None:
            self._answer = self.controller.solve(request)
        else:
            self._solving = self._worker.submit(self.controller.solve, request)

    def _report_misses(self, result: StepResult) -> None:
        """Log deadline misses, at most once per :class:`MissReport` period."""
        stats = result.stats
        fresh = self._miss_report.due(time.monotonic(), stats.deadline_misses)
        if fresh is not None:
            LOG.warning(
                "%s missed its %.0f ms solve budget %d time(s) since the last report "
                "(%d of %d solves since start, window p95 %.1f ms, %d periods overrun); "
                "each miss sent the safe fallback (late-safe: the flown plan's next inputs)",
                self.identity.controller,
                self.controller.spec.time_budget * 1e3,
                fresh,
                stats.deadline_misses,
                stats.solves,
                _finite(stats.p95) * 1e3,
                self.overruns,
            )

    def run(self, max_steps: int | None = None) -> None:
        """Step every ``samplingTime`` on the monotonic clock until :meth:`stop` (with
        ``use_sim_time``: every control tick of the odometry, :meth:`run_on_odometry`).

        A late-safe controller solves in a worker thread, so the ticks (and the flown
        plan's inputs while a solve is late) go out on time however long a solve takes;
        what can still delay a tick is the machine itself, or one solver call that holds
        the interpreter lock (a few milliseconds per CasADi call, measured).
        """
        if self.use_sim_time:
            self.run_on_odometry(max_steps)
            return
        period = self.controller.spec.sampling_time
        start = time.monotonic()
        next_status = start
        step = 0
        if self.controller.late_safe:
            self._worker = ThreadPoolExecutor(1, thread_name_prefix="cnmpc-solve")
        try:
            while not self._stop.is_set() and (max_steps is None or step < max_steps):
                self.tick()
                step += 1
                if time.monotonic() >= next_status:
                    self.publish_status()
                    next_status += STATUS_PERIOD
                deadline = start + step * period
                late = time.monotonic() - deadline
                if late > 0:
                    skipped = int(late // period) + 1
                    self.overruns += skipped
                    step += skipped
                    deadline = start + step * period
                self._stop.wait(max(0.0, deadline - time.monotonic()))
        finally:
            if self._worker is not None:
                self._worker.shutdown(wait=True, cancel_futures=True)
                self._worker, self._solving = None, None

    def run_on_odometry(self, max_steps: int | None = None) -> None:
        """Step once per control tick of the odometry's clock until :meth:`stop`.

        Wakes on every message; steps when every agent's newest odometry has reached a tick
        (``k * samplingTime``) newer than the last one stepped, at the newest stamp. Wall time
        only paces the status messages (once a second) and the health probe."""
        period = self.controller.spec.sampling_time
        next_status = time.monotonic()
        steps = 0
        while not self._stop.is_set() and (max_steps is None or steps < max_steps):
            self._arrived.wait(0.05)
            self._arrived.clear()
            self.drain()
            stamps = self.controller.odometry_stamps()
            tick = due_tick(stamps, period, self._last_tick)
            if tick is not None:
                self._last_tick = tick
                self.tick(max(stamps))
                steps += 1
            self.last_tick = time.monotonic()
            if time.monotonic() >= next_status:
                self.publish_status()
                next_status = time.monotonic() + STATUS_PERIOD

    def stop(self) -> None:
        """Make :meth:`run` return after the current step."""
        self._stop.set()
        self._arrived.set()

    def healthy(self) -> bool:
        """True while the loop has stepped (with ``use_sim_time``: woken) within the last five
        periods."""
        period = self.controller.spec.sampling_time
        return self.last_tick > 0 and time.monotonic() - self.last_tick < 5 * period + 1.0

    def publish_status(self) -> None:
        """Publish the sliding-window solve statistics."""
        if self._status is None:
            return
        stats = self.controller.stats.snapshot()
        progress = self.controller.progress.snapshot()
        self._status.publish(
            ControllerStatus(
                header=Header(stamp=time_from_seconds(self.clock())),
                controller_id=self.identity.controller,
                generation=self.identity.generation,
                agents=list(self.identity.agents),
                ready=self.ready,
                solve_time_median=_finite(stats.median),
                solve_time_p95=_finite(stats.p95),
                solve_time_max=_finite(stats.max),
                solves=stats.solves,
                deadline_misses=stats.deadline_misses,
                fallbacks=stats.fallbacks,
                rejected_inputs=sum(stats.rejected.values()),
                stalled=progress.stalled,
                no_progress_seconds=progress.no_progress_seconds,
            )
        )

    def metrics(self) -> str:
        """Render Prometheus metrics of the solver and the loop."""
        stats = self.controller.stats.snapshot()
        progress = self.controller.progress.snapshot()
        label = f'controller="{self.identity.controller}"'
        lines = [
            *histogram_lines(
                "cnmpc_solve_seconds",
                "Solve time since start",
                label,
                list(zip(BUCKETS, stats.bucket_counts, strict=True)),
                stats.total_seconds,
                stats.solves,
            ),
            *metric_lines(
                "cnmpc_solve_window_seconds",
                f"Solve-time quantiles over the last {WINDOW} solves",
                "gauge",
                {
                    f'{label},quantile="0.5"': _finite(stats.median),
                    f'{label},quantile="0.95"': _finite(stats.p95),
                    f'{label},quantile="1"': _finite(stats.max),
                },
            ),
            *metric_lines(
                "cnmpc_solves_total", "Solves since start", "counter", {label: stats.solves}
            ),
            *metric_lines(
                "cnmpc_deadline_misses_total",
                "Solves past timeBudget",
                "counter",
                {label: stats.deadline_misses},
            ),
            *metric_lines(
                "cnmpc_fallbacks_total",
                "Steps that sent the safe fallback",
                "counter",
                {label: stats.fallbacks},
            ),
            *metric_lines(
                "cnmpc_rejected_inputs_total",
                "Input messages rejected",
                "counter",
                {
                    f'{label},reason="{reason}"': count
                    for reason, count in sorted(stats.rejected.items())
                }
                or {label: 0},
            ),
            *metric_lines(
                "cnmpc_commands_published_total",
                "Commands published",
                "counter",
                {label: self.commands_published},
            ),
            *metric_lines(
                "cnmpc_loop_overruns_total",
                "Control periods skipped",
                "counter",
                {label: self.overruns},
            ),
            *metric_lines(
                "cnmpc_late_ticks_total",
                "Ticks without a ready answer (the flown plan's next inputs were sent)",
                "counter",
                {label: self.controller.late_ticks},
            ),
            *metric_lines(
                "cnmpc_ready", "1 while solutions are valid", "gauge", {label: int(self.ready)}
            ),
            *metric_lines(
                "cnmpc_stalled",
                "1 while the agents made no progress towards their references for a window",
                "gauge",
                {label: int(progress.stalled)},
            ),
            *metric_lines(
                "cnmpc_no_progress_seconds",
                "Seconds since the distance still to go last shrank",
                "gauge",
                {label: progress.no_progress_seconds},
            ),
            *metric_lines(
                "cnmpc_stalls_total",
                "Times the controller became stalled",
                "counter",
                {label: progress.stalls},
            ),
            *metric_lines(
                "cnmpc_compiled_rollouts",
                "1 when every rollout the solver loaded runs compiled (make build-native), "
                "0 when some run in CasADi's VM",
                "gauge",
                {label: int(native.path_taken(native.loaded()) == "compiled")},
            ),
            *metric_lines(
                "cnmpc_compensated_delay_seconds",
                "Round trip fed to the predictor",
                "gauge",
                {label: self.controller.delay},
            ),
        ]
        return "\n".join(lines) + "\n"


def _finite(value: float) -> float:
    return value if value == value else 0.0

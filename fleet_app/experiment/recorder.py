"""The experiment's recorder: what ROS 2 and the controllers' cgroups show, into one record.

A thin shell: it subscribes to every agent's odometry (its position, stamped by the agent's
clock, against the mission's target at that instant: the tracking error) and link state
(the proxy's measured delays), and to ``/fleet/controller_status``; once a second it reads
each running controller's cgroup CPU counter. `record` returns the `ExperimentRecord`.

The odometry is polled (`Transport.subscribe_polled`, every `ODOMETRY_POLL_S`), not taken by
callbacks: the recorder shares the 2 cores with the cluster it measures, and ten agents' 50 Hz
odometry through rclpy's executor cost it about 0.15 cores, a take a sixth of that.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from cnmpc_fleet.contracts import CONTROLLER_STATUS_TOPIC, agent_topic
from cnmpc_fleet.ros import topics
from cnmpc_fleet.ros.fleet_msgs import ControllerStatus, LinkState
from cnmpc_fleet.ros.msgs import MultiDOFJointTrajectory, Odometry
from cnmpc_fleet.ros.transport import PolledSubscription, Subscription, Transport
from fleet_app.experiment.mission import ExperimentMission
from fleet_app.experiment.record import (
    AgentDelays,
    ControllerTrace,
    ExperimentRecord,
    Tracking,
)

TRACKING_STEP = 0.1
"""s: the tracking error is kept on a 10 Hz grid (the last sample in each step)."""
CPU_PERIOD = 1.0
ODOMETRY_POLL_S = 0.05
"""s between takes of the odometry: within the subscriptions' keep-last depth (5 samples, 0.1 s
at 50 Hz) and twice per tracking step, so each step keeps a sample even when a take is late."""


@dataclass
class Watched:
    """A running controller whose cgroup is read."""

    name: str
    generation: int
    agents: tuple[int, ...]
    usage: Callable[[], float]
    """its cgroup's CPU seconds so far"""
    limit_cores: float
    last: tuple[float, float] | None = None
    """(wall time, usage) of the previous reading"""


@dataclass
class _Errors:
    bins: dict[int, dict[int, float]] = field(default_factory=dict)
    """agent -> step index -> error"""


class ExperimentRecorder:
    """Subscribes for one mission; call `start` at mission time 0 and `record` at the end."""

    def __init__(
        self,
        transport: Transport,
        mission: ExperimentMission,
        *,
        follow_references: bool = False,
    ) -> None:
        """``follow_references``: the target of an agent is the last ``/uav<i>/reference``
        received (someone else, the planner pod, flies the mission), not ``mission``'s own."""
        self.transport, self.mission = transport, mission
        self.follow_references = follow_references
        self._references: dict[int, tuple[float, float, float]] = {}
        self.mission_start: float | None = None
        """wall-clock (epoch) seconds of mission time 0"""
        self.together: Callable[[int, int], bool] = lambda a, b: True
        self.first_odometry_stamp: float | None = None
        """the earliest agent send time seen [epoch s]: the simulator's clock origin"""
        self._lock = threading.Lock()
        self._errors = _Errors()
        self._delays: dict[int, AgentDelays] = {}
        self._statuses: dict[tuple[str, int], ControllerStatus] = {}
        self._traces: dict[str, ControllerTrace] = {}
        self._watched: dict[tuple[str, int], Watched] = {}
        self._stop = threading.Event()
        self._subscriptions: list[Subscription | PolledSubscription[Any]] = []
        self._odometry: dict[int, PolledSubscription[Odometry]] = {}
        for agent in range(1, max(mission.schedule) + 1):
            self._odometry[agent] = transport.subscribe_polled(
                agent_topic(agent, "odometry"), Odometry, topics.STREAM_SUBSCRIBER
            )
            self._subscriptions.append(self._odometry[agent])
            self._subscriptions.append(
                transport.subscribe(agent_topic(agent, "link"), LinkState, self._link_of(agent))
            )
            if follow_references:
                self._subscriptions.append(
                    transport.subscribe(
                        agent_topic(agent, "reference"),
                        MultiDOFJointTrajectory,
                        self._reference_of(agent),
                        topics.REFERENCE_QOS,
                    )
                )
        self._subscriptions.append(
            transport.subscribe(CONTROLLER_STATUS_TOPIC, ControllerStatus, self._status)
        )
        self._sampler = threading.Thread(target=self._sample_loop, daemon=True)
        self._sampler.start()

    def start(self, mission_start: float) -> None:
        """Begin mission time at wall-clock ``mission_start`` [s since the epoch]: tracking
        and CPU samples are kept from now on (odometry before it only gives
        `first_odometry_stamp`)."""
        self.mission_start = mission_start

    def mission_time(self, wall: float | None = None) -> float:
        """Return mission time [s] of a wall-clock instant (now by default)."""
        assert self.mission_start is not None
        return (time.time() if wall is None else wall) - self.mission_start

    def watch(self, controller: Watched) -> None:
        """Read this controller's cgroup from now on."""
        with self._lock:
            self._watched[(controller.name, controller.generation)] = controller

    def unwatch(self, name: str, generation: int) -> None:
        """Stop reading a controller that was replaced."""
        with self._lock:
            self._watched.pop((name, generation), None)

    def close(self) -> None:
        """Stop sampling and listening."""
        self._stop.set()
        if self._sampler.is_alive():
            self._sampler.join(timeout=5)
        for subscription in self._subscriptions:
            subscription.close()

    def record(self) -> ExperimentRecord:
        """Return what was recorded (tracking on the 10 Hz grid)."""
        with self._lock:
            steps = sorted({k for bins in self._errors.bins.values() for k in bins})
            grid = list(range(steps[0], steps[-1] + 1)) if steps else []
            tracking = Tracking(
                [round(k * TRACKING_STEP, 3) for k in grid],
                {
                    agent: [bins.get(k, math.nan) for k in grid]
                    for agent, bins in sorted(self._errors.bins.items())
                },
            )
            return ExperimentRecord(
                tracking=tracking,
                delays=dict(self._delays),
                controllers=dict(self._traces),
            )

    def _take_odometry(self) -> None:
        """Take every agent's odometry since the last take into the tracking bins."""
        for agent, subscription in self._odometry.items():
            for msg in subscription.take():
                self._track(agent, msg)

    def _track(self, agent: int, msg: Odometry) -> None:
        stamp = msg.header.stamp.sec + msg.header.stamp.nanosec / 1e9
        if self.first_odometry_stamp is None or stamp < self.first_odometry_stamp:
            self.first_odometry_stamp = stamp
        if self.mission_start is None:
            return
        now = self.mission_time(stamp)
        if now < 0 or now > self.mission.duration:
            return
        if self.follow_references:
            target = self._references.get(agent)
        else:
            target = self.mission.targets(now, self.together).get(agent)
        if target is None:
            return
        p = msg.pose.pose.position
        error = math.dist((p.x, p.y, p.z), target)
        with self._lock:
            self._errors.bins.setdefault(agent, {})[int(now // TRACKING_STEP)] = error

    def _reference_of(self, agent: int) -> Callable[[MultiDOFJointTrajectory], None]:
        def take(msg: MultiDOFJointTrajectory) -> None:
            if not msg.points or not msg.points[0].transforms:
                return
            t = msg.points[0].transforms[0].translation
            self._references[agent] = (float(t.x), float(t.y), float(t.z))

        return take

    def _link_of(self, agent: int) -> Callable[[LinkState], None]:
        def take(msg: LinkState) -> None:
            if self.mission_start is None:
                return
            now = self.mission_time()
            with self._lock:
                delays = self._delays.setdefault(agent, AgentDelays())
                delays.uplink.add(now, float(msg.uplink_delay))
                delays.downlink.add(now, float(msg.downlink_delay))
                delays.round_trip.add(now, float(msg.round_trip))

        return take

    def _status(self, msg: ControllerStatus) -> None:
        with self._lock:
            self._statuses[(msg.controller_id, int(msg.generation))] = msg

    def _sample_loop(self) -> None:
        """Take the odometry every `ODOMETRY_POLL_S`; from `start` on, read the cgroups every
        `CPU_PERIOD`."""
        next_cpu: float | None = None
        while not self._stop.wait(ODOMETRY_POLL_S):
            self._take_odometry()
            if self.mission_start is None:
                continue
            now = time.monotonic()
            if next_cpu is None:
                next_cpu = now + CPU_PERIOD
            elif now >= next_cpu:
                next_cpu += CPU_PERIOD
                self._sample(time.time())

    def _sample(self, wall: float) -> None:
        with self._lock:
            watched = list(self._watched.values())
        for controller in watched:
            try:
                usage = controller.usage()
            except OSError:
                continue
            previous, controller.last = controller.last, (wall, usage)
            if previous is None or wall <= previous[0]:
                continue
            cores = (usage - previous[1]) / (wall - previous[0])
            key = f"{controller.name}@g{controller.generation}"
            now = self.mission_time(wall)
            with self._lock:
                status = self._statuses.get((controller.name, controller.generation))
                trace = self._traces.setdefault(
                    key,
                    ControllerTrace(
                        agents=list(controller.agents), cpu_limit_cores=controller.limit_cores
                    ),
                )
                trace.cpu_cores.add(now, cores)
                if status is not None:
                    trace.solve_median.add(now, float(status.solve_time_median))
                    trace.solve_p95.add(now, float(status.solve_time_p95))
                    trace.deadline_misses.add(now, float(status.deadline_misses))


def summary_of(record: ExperimentRecord) -> dict[str, Any]:
    """Return how much the record holds (for the progress line)."""
    return {
        "tracking_samples": len(record.tracking.time),
        "agents_with_delays": len(record.delays),
        "controllers": len(record.controllers),
    }

"""The mission planner node: mission topics in, references and the assignment out, Fleet patched.

A thin shell around `Mission`: callbacks only queue, and one loop (``rate`` Hz) drains the
queue, reads the Fleet, patches ``spec.agents`` when a different count was asked for,
republishes the operator's assignment when its generation moves, holds the crossing while
the Fleet migrates (`assignment.migrating`), and publishes every agent's reference. It works
on either ROS backend and against any Kubernetes API server.

Topics (docs/architecture.md): in `/fleet/mission/desired_agents` (std_msgs/UInt32),
`/fleet/mission/command` (std_msgs/String: takeoff, land), `/uav<i>/odometry`; out
`/uav<i>/reference`, `/fleet/assignment` (latched), `/fleet/mission/state` (latched
std_msgs/String: grounded, airborne, landing).

An agent's odometry (50 Hz on the proxy's side) is subscribed only while the mission needs its
position (`Mission.needs_position`: grounded, landing, or airborne without an anchor yet).
Every message taken costs this Python process a few tenths of a millisecond in rclpy's
executor and the proxy one more DDS write: measured in `fleet experiment --cluster`, the
planner used 0.17-0.21 cores following 10 agents it had anchored long before, on a 2-core
machine where the CNMPC pods and the proxy share what is left.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

from cnmpc_fleet.contracts import (
    ASSIGNMENT_TOPIC,
    DESIRED_AGENTS_TOPIC,
    MISSION_COMMAND_TOPIC,
    MISSION_STATE_TOPIC,
    agent_topic,
)
from cnmpc_fleet.ros import topics
from cnmpc_fleet.ros.fleet_msgs import Assignment
from cnmpc_fleet.ros.msgs import MultiDOFJointTrajectory, Odometry, String, UInt32
from cnmpc_fleet.ros.transport import Publisher, Subscription, Transport
from mission_planner.assignment import assignment_from_status, migrating, owners
from mission_planner.formation import Point
from mission_planner.kube import MISSION_ANNOTATION
from mission_planner.mission import Mission, Refused
from mission_planner.references import reference_message

LOG = logging.getLogger("mission_planner")


class Fleets(Protocol):
    """What the node needs of the Kubernetes API (`mission_planner.kube.FleetClient`)."""

    name: str

    def get(self) -> dict[str, Any] | None: ...

    def set_agents(self, agents: int) -> None: ...

    def set_mission_state(self, text: str) -> None: ...


@dataclass
class PlannerCounters:
    """What the node counted."""

    steps: int = 0
    refused: int = 0
    patches: int = 0
    assignments: int = 0
    api_errors: int = 0


class PlannerNode:
    """One mission planner for one Fleet."""

    def __init__(
        self,
        transport: Transport,
        fleets: Fleets,
        mission: Mission,
        rate: float = 2.0,
        clock_ns: Callable[[], int] = time.time_ns,
    ) -> None:
        """``clock_ns``: the mission's clock (it times the crossing and stamps the
        references); the wall clock in a cluster, the simulation's in `fleet demo`."""
        self.transport, self.fleets, self.mission, self.rate = transport, fleets, mission, rate
        self.clock_ns = clock_ns
        self.targets: dict[int, Point] = {}
        """the targets published last, by agent id"""
        self.counters = PlannerCounters()
        self.agents = 0
        self.last_step = 0.0
        """monotonic time of the last step (0 before the first)"""
        self._inbox: deque[tuple[str, int, Any]] = deque()
        """(kind, agent id or 0, message), handled in order on the loop's thread"""
        self._references: dict[int, Publisher[MultiDOFJointTrajectory]] = {}
        self._odometry: dict[int, Subscription] = {}
        self._published_generation: int | None = None
        self._owners: dict[int, str] = {}
        self._published_phase: str | None = None
        self._saved_mission: str | None = None
        """the mission annotation as last read or written; None until the Fleet was read"""
        self._stop = threading.Event()
        self._assignment = transport.publisher(ASSIGNMENT_TOPIC, Assignment, topics.ASSIGNMENT_QOS)
        self._state = transport.publisher(MISSION_STATE_TOPIC, String, topics.MISSION_STATE_QOS)
        self._inputs = [
            transport.subscribe(DESIRED_AGENTS_TOPIC, UInt32, self._queue("desired")),
            transport.subscribe(MISSION_COMMAND_TOPIC, String, self._queue("command")),
        ]

    def _queue(self, kind: str, agent_id: int = 0) -> Callable[[Any], None]:
        return lambda msg: self._inbox.append((kind, agent_id, msg))

    def run(self) -> None:
        """Step at ``rate`` until `stop`."""
        while not self._stop.is_set():
            self.step()
            self._stop.wait(1.0 / self.rate)

    def stop(self) -> None:
        """Make `run` return after the current step."""
        self._stop.set()

    def close(self) -> None:
        """Stop listening (the transport stays the caller's)."""
        for subscription in [*self._inputs, *self._odometry.values()]:
            subscription.close()

    def step(self) -> None:
        """Drain inputs, reconcile the Fleet, publish the assignment and the references."""
        self.counters.steps += 1
        self.last_step = time.monotonic()
        self._drain()
        try:
            fleet = self.fleets.get()
        except Exception:
            self.counters.api_errors += 1
            LOG.warning("cannot read Fleet %s", self.fleets.name, exc_info=True)
            fleet = None
        if fleet is not None:
            if self._saved_mission is None:
                self._restore(fleet)
            self._reconcile(fleet)
        now = self.clock_ns()
        if fleet is not None:
            self.mission.hold(now / 1e9, migrating(fleet))
        targets = self.mission.targets(range(1, self.agents + 1), now / 1e9, self._together)
        self.targets = targets
        self._follow_positions()
        for agent_id, target in targets.items():
            self._references[agent_id].publish(reference_message(agent_id, target, now))
        if self.mission.phase.value != self._published_phase:
            self._published_phase = self.mission.phase.value
            self._state.publish(String(self._published_phase))  # latched: late joiners get it
        if fleet is not None:
            self._save()

    def _restore(self, fleet: dict[str, Any]) -> None:
        """Take the mission back from the Fleet's annotation (a restart while airborne)."""
        text = fleet.get("metadata", {}).get("annotations", {}).get(MISSION_ANNOTATION)
        self._saved_mission = text or ""
        if not text:
            return
        try:
            outcome = self.mission.restore(json.loads(text))
        except ValueError as error:
            outcome = Refused(f"mission annotation is not JSON: {error}")
        if isinstance(outcome, Refused):
            self.counters.refused += 1
            LOG.warning("mission annotation ignored: %s", outcome.reason)
        else:
            LOG.info("mission restored from the Fleet: %s", self.mission.phase.value)

    def _save(self) -> None:
        text = json.dumps(self.mission.snapshot(), sort_keys=True)
        if text == self._saved_mission:
            return
        try:
            self.fleets.set_mission_state(text)
            self._saved_mission = text
        except Exception:
            self.counters.api_errors += 1
            LOG.warning("cannot save the mission to Fleet %s", self.fleets.name, exc_info=True)

    def _drain(self) -> None:
        while self._inbox:
            kind, agent_id, msg = self._inbox.popleft()
            if kind == "odometry":
                if agent_id not in self._odometry:
                    continue  # queued before its subscription closed: not a current position
                position = msg.pose.pose.position
                self.mission.observe(agent_id, (position.x, position.y, position.z))
                continue
            if kind == "desired":
                outcome = self.mission.desire(msg.data)
            else:
                outcome = self.mission.command(msg.data)
            if isinstance(outcome, Refused):
                self.counters.refused += 1
                LOG.warning("refused: %s", outcome.reason)

    def _reconcile(self, fleet: dict[str, Any]) -> None:
        agents = int(fleet.get("spec", {}).get("agents", 0))
        desired = self.mission.desired_agents
        if desired is not None and desired != agents:
            try:
                self.fleets.set_agents(desired)
                self.counters.patches += 1
                LOG.info("Fleet %s: spec.agents %d -> %d", self.fleets.name, agents, desired)
                agents = desired
            except Exception:
                self.counters.api_errors += 1
                LOG.warning("cannot patch Fleet %s", self.fleets.name, exc_info=True)
        self._track(agents)
        assignment = assignment_from_status(self.fleets.name, fleet.get("status"))
        self._owners = owners(assignment)
        if assignment is not None and assignment.generation != self._published_generation:
            self._assignment.publish(assignment)
            self._published_generation = assignment.generation
            self.counters.assignments += 1
            LOG.info("assignment generation %d published", assignment.generation)

    def _follow_positions(self) -> None:
        """Subscribe to the odometry of the agents whose position the mission needs, and
        close the others' (their last position forgotten with it)."""
        for agent_id in range(1, self.agents + 1):
            needed = self.mission.needs_position(agent_id)
            if needed and agent_id not in self._odometry:
                self._listen(agent_id)
            elif not needed and agent_id in self._odometry:
                self._unlisten(agent_id)
                self.mission.drop_position(agent_id)

    def _listen(self, agent_id: int) -> None:
        self._odometry[agent_id] = self.transport.subscribe(
            agent_topic(agent_id, "odometry"),
            Odometry,
            self._queue("odometry", agent_id),
            topics.STREAM_SUBSCRIBER,
        )

    def _unlisten(self, agent_id: int) -> None:
        subscription = self._odometry.pop(agent_id, None)
        if subscription is not None:
            subscription.close()

    @property
    def followed(self) -> list[int]:
        """The agents whose odometry is subscribed now."""
        return sorted(self._odometry)

    def _together(self, first: int, second: int) -> bool:
        """Say whether one controller flies both agents (only such pairs may cross)."""
        owner = self._owners.get(first)
        return owner is not None and owner == self._owners.get(second)

    def _track(self, agents: int) -> None:
        """Follow agents 1..agents: their references out, their odometry in while needed."""
        for agent_id in range(self.agents + 1, agents + 1):
            self._references[agent_id] = self.transport.publisher(
                agent_topic(agent_id, "reference"), MultiDOFJointTrajectory, topics.REFERENCE_QOS
            )
            if self.mission.needs_position(agent_id):
                self._listen(agent_id)
        for agent_id in range(agents + 1, self.agents + 1):
            self._unlisten(agent_id)
            self.mission.forget(agent_id)
        self.agents = agents

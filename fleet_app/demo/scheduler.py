"""The local scheduler: the operator and the planner of a cluster, with processes for pods.

What runs in a cluster runs here, with the same code: the operator's pure reconcile
(`fleet_operator.reconcile.reconcile`: plan, generations, desired Deployments and its rollout
rules, make-before-break) over an in-memory Fleet, and the real mission planner node
(`mission_planner.node.PlannerNode`), which republishes the Fleet status' assignment on the
latched `/fleet/assignment` when its generation moves and, once its mission has taken off,
every agent's reference. Only the kubelet is local: each desired Deployment is one
`fleet cnmpc` process started with the Deployment's own container arguments (its probes on a
free loopback port), updated surge-first like a Deployment (`maxSurge 1, maxUnavailable 0`):
the new process starts, and the old one stops ``handover_grace`` after the new one reports
``ready`` at its generation on `/fleet/controller_status`. So the rollout is the operator's:
a controller handing agents over keeps flying them until the controllers receiving them are
ready, surplus controllers go only when every remaining one is ready, and the proxy switches
each agent on its new owner's first command.
"""

from __future__ import annotations

import dataclasses
import datetime
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from cnmpc_fleet.command_auth import ENV_COMMAND_KEY
from cnmpc_fleet.contracts import (
    CONTROLLER_LABEL,
    CONTROLLER_STATUS_TOPIC,
    GENERATION_ANNOTATION,
    MISSION_ANNOTATION,
)
from cnmpc_fleet.ros import topics
from cnmpc_fleet.ros.fleet_msgs import ControllerStatus
from cnmpc_fleet.ros.transport import Transport
from cnmpc_fleet.spec.model import FleetSpec
from cnmpc_fleet.spec.parse import spec_to_dict
from fleet_operator.desired import FleetRef
from fleet_operator.diff import ObjectKey
from fleet_operator.partition import Migration
from fleet_operator.reconcile import ClusterView, reconcile
from mission_planner.formation import Point
from mission_planner.mission import Mission
from mission_planner.node import PlannerNode

LOOP_PERIOD = 0.1
"""Wall seconds between reconcile passes while a change rolls out."""
LOCAL_NAMESPACE = "local"


class SchedulerError(RuntimeError):
    """A controller process died or never became ready; the message says which and why."""


@dataclass
class ControllerProcess:
    """One running `fleet cnmpc` (a pod): who it is and its process; with ``spec.replicas >
    1`` the first instance, the others in ``standbys`` (hot standby: same inputs, warm plans;
    the proxy forwards one instance per agent at a time)."""

    name: str
    agents: tuple[int, ...]
    generation: int
    process: subprocess.Popen[bytes]
    log: IO[bytes]
    instance: str = ""
    standbys: list[ControllerProcess] = field(default_factory=list)

    def instances(self) -> list[ControllerProcess]:
        """Return every instance of this controller, this one first."""
        return [self, *self.standbys]

    def alive(self) -> bool:
        """Whether at least one instance still runs."""
        return any(c.process.poll() is None for c in self.instances())

    def stop(self, timeout: float = 10.0) -> int:
        """Stop every instance: SIGTERM, then SIGKILL after ``timeout``; return the first
        instance's exit code (idempotent)."""
        for standby in self.standbys:
            standby.stop(timeout)
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
            try:
                self.process.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        self.log.close()
        return int(self.process.returncode)


@dataclass(frozen=True)
class Handover:
    """What one change of the agent count did."""

    agents: int
    generation: int
    controllers: dict[str, tuple[tuple[int, ...], int]]
    """name -> (agents, generation) after the change"""
    started: tuple[str, ...]
    stopped: tuple[str, ...]
    migrations: tuple[Migration, ...]
    seconds: float
    """from the request until the Fleet is Ready (every controller ready, old pods gone)"""


class LocalFleet:
    """The Fleet resource in memory: what the planner reads and patches, and its status."""

    def __init__(self, name: str, spec: FleetSpec) -> None:
        self.name = name
        self.spec = spec
        self.generation = 1
        """metadata.generation: moves with every change of the spec"""
        self.status: dict[str, Any] = {}
        self.annotations: dict[str, str] = {}
        self.lock = threading.Lock()

    def get(self) -> dict[str, Any] | None:
        """Return the Fleet as the apiserver would (name, annotations, spec.agents, status)."""
        with self.lock:
            return {
                "metadata": {"name": self.name, "annotations": dict(self.annotations)},
                "spec": {"agents": self.spec.agents},
                "status": dict(self.status),
            }

    def set_agents(self, agents: int) -> None:
        """Patch spec.agents (what `kubectl scale` and the planner do)."""
        with self.lock:
            if agents != self.spec.agents:
                self.spec = dataclasses.replace(self.spec, agents=agents)
                self.generation += 1

    def set_mission_state(self, text: str) -> None:
        """Keep the planner's mission annotation."""
        with self.lock:
            self.annotations[MISSION_ANNOTATION] = text


@dataclass
class _Deployment:
    """One desired Deployment and the processes that are its pods."""

    manifest: dict[str, Any]
    template: int
    """the Deployment's metadata.generation: how often its pod template changed"""
    current: ControllerProcess | None = None
    """the pod of the current template"""
    old: list[ControllerProcess] = dataclasses.field(default_factory=list)
    """pods of earlier templates, kept until the current one is ready (surge)"""


def _identity(manifest: dict[str, Any]) -> tuple[str, int]:
    """The controller and generation a Deployment's pods run."""
    meta = manifest["metadata"]
    return meta["labels"][CONTROLLER_LABEL], int(meta["annotations"][GENERATION_ANNOTATION])


def _now() -> str:
    return datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


class LocalScheduler:
    """Run the operator's reconcile for a changing agent count, with processes for pods."""

    def __init__(
        self,
        spec: FleetSpec,
        transport: Transport,
        fleet: str,
        log_dir: Path,
        ready_timeout: float = 120.0,
        handover_grace: float = 1.0,
        progress: Callable[[str], None] = lambda _line: None,
        on_start: Callable[[ControllerProcess], None] = lambda _controller: None,
        command_key: bytes | None = None,
        use_sim_time: bool = False,
        mission: Mission | None = None,
        mission_clock_ns: Callable[[], int] = time.time_ns,
    ) -> None:
        """``command_key``: handed to every controller process ($FLEET_COMMAND_KEY) to sign
        its commands with. ``use_sim_time``: every controller steps on the odometry's clock
        (`fleet cnmpc --use-sim-time`). ``mission`` and ``mission_clock_ns``: the planner's
        mission (default: one that never takes off, so the planner only publishes the
        assignment) and its clock."""
        self.spec = spec
        self.fleet = LocalFleet(fleet, spec)
        self.ref = FleetRef(fleet, LOCAL_NAMESPACE)
        self.log_dir = log_dir
        self.ready_timeout = ready_timeout
        self.handover_grace = handover_grace
        self.progress = progress
        self.on_start = on_start
        """called with each controller process right after it started (e.g. to cgroup it)"""
        self.command_key = command_key
        self.use_sim_time = use_sim_time
        self.deployments: dict[str, _Deployment] = {}
        self.services: dict[str, dict[str, Any]] = {}
        """the Services the operator asked for (nothing serves them here)"""
        self.started: list[ControllerProcess] = []
        """every process ever started, running or not"""
        self.statuses: dict[tuple[str, int], ControllerStatus] = {}
        self._status_lock = threading.Lock()
        self._subscription = transport.subscribe(
            CONTROLLER_STATUS_TOPIC, ControllerStatus, self._on_status, topics.STATUS_QOS
        )
        self._announced_generation = 0
        self._announced: set[tuple[str, int]] = set()
        """(controller, generation) whose readiness was reported"""
        self._pass = threading.Lock()
        """held through one reconcile pass and by `close`: apply() may run in another thread
        than check_alive() and close() (the experiment's)"""
        self._closed = False
        self._planner_lock = threading.Lock()
        self.planner = PlannerNode(
            transport, self.fleet, mission or Mission(), clock_ns=mission_clock_ns
        )
        """the real planner node: the status' assignment on /fleet/assignment, references"""

    @property
    def running(self) -> dict[str, ControllerProcess]:
        """The current pod of every Deployment, by controller name."""
        return {
            _identity(d.manifest)[0]: d.current
            for d in list(self.deployments.values())
            if d.current is not None
        }

    @property
    def generation(self) -> int:
        """The fleet's assignment generation (0 before the first plan)."""
        with self.fleet.lock:
            return int(self.fleet.status.get("assignmentGeneration", 0))

    def step_planner(self) -> None:
        """Run one step of the planner node (from any thread)."""
        with self._planner_lock:
            self.planner.step()

    def planner_targets(self) -> dict[int, Point]:
        """Return the targets the planner published last, by agent id."""
        with self._planner_lock:
            return dict(self.planner.targets)

    def _on_status(self, status: ControllerStatus) -> None:
        with self._status_lock:
            self.statuses[(status.controller_id, status.generation)] = status

    def _ready(self, process: ControllerProcess | None) -> bool:
        if process is None:
            return False
        with self._status_lock:
            status = self.statuses.get((process.name, process.generation))
        return status is not None and status.ready

    def apply(self, agents: int) -> Handover:
        """Scale the Fleet to ``agents`` and run reconcile passes until it is Ready."""
        began = time.monotonic()
        self.fleet.set_agents(agents)
        first_started = len(self.started)
        stopped: list[str] = []
        while True:
            with self._pass:
                if self._closed:
                    raise SchedulerError("the local scheduler was closed during the change")
                gone, converged = self._reconcile_once()
            stopped += gone
            self.check_alive()
            self._report()
            if converged:
                break
            if time.monotonic() - began > self.ready_timeout:
                self._time_out()
            time.sleep(LOOP_PERIOD)
        with self.fleet.lock:
            status = dict(self.fleet.status)
        return Handover(
            agents=agents,
            generation=int(status.get("assignmentGeneration", 0)),
            controllers={
                str(c["name"]): (tuple(int(a) for a in c["agents"]), int(c["generation"]))
                for c in status.get("controllers", [])
            },
            started=tuple(dict.fromkeys(p.name for p in self.started[first_started:])),
            stopped=tuple(dict.fromkeys(stopped)),
            migrations=tuple(
                Migration(int(m["agent"]), m["from"], str(m["to"]))
                for m in status.get("migrations", [])
            ),
            seconds=time.monotonic() - began,
        )

    def _reconcile_once(self) -> tuple[list[str], bool]:
        """One reconcile pass and what the kubelet does about it; return who was stopped and
        whether the Fleet has converged (Ready, nothing left to apply, no old pods)."""
        with self.fleet.lock:
            raw, generation, status = (
                spec_to_dict(self.fleet.spec),
                self.fleet.generation,
                dict(self.fleet.status),
            )
        outcome = reconcile(
            self.ref, raw, generation, status, ClusterView(live=self._live()), _now()
        )
        with self.fleet.lock:
            self.fleet.status = {**self.fleet.status, **outcome.status}
        self.step_planner()
        for manifest in outcome.changes.apply:
            if manifest["kind"] == "Deployment":
                self._apply(manifest)
            else:
                self.services[manifest["metadata"]["name"]] = manifest
        stopped: list[str] = []
        for kind, name in outcome.changes.delete:
            if kind == "Deployment" and name in self.deployments:
                stopped += self._delete(name)
            if kind == "Service":
                self.services.pop(name, None)
        stopped += self._roll()
        ready: dict[str, Any] = next(
            (c for c in outcome.status.get("conditions", []) if c["type"] == "Ready"), {}
        )
        converged = (
            ready.get("status") == "True"
            and not outcome.changes.apply
            and all(not d.old for d in self.deployments.values())
        )
        return stopped, converged

    def _time_out(self) -> None:
        late = [
            d.current
            for d in self.deployments.values()
            if d.current is not None and not self._ready(d.current)
        ]
        names = ", ".join(f"{p.name} (generation {p.generation})" for p in late)
        logs = ", ".join(p.log.name for p in late)
        raise SchedulerError(
            f"{names or 'the fleet'} not ready after {self.ready_timeout:.0f} s; "
            f"its log: {logs or self.log_dir}"
        )

    def _report(self) -> None:
        """Say once when a pod is ready and when the planner published a new assignment."""
        for process in self.running.values():
            key = (process.name, process.generation)
            if key not in self._announced and self._ready(process):
                self._announced.add(key)
                self.progress(f"{process.name} (generation {process.generation}) ready")
        generation = self.generation
        if generation and generation != self._announced_generation:
            self._announced_generation = generation
            with self.fleet.lock:
                controllers = list(self.fleet.status.get("controllers", []))
            self.progress(
                f"assignment generation {generation} (published by the planner): "
                + ", ".join(f"{c['name']} {c['agents']}" for c in controllers)
            )

    def _live(self) -> dict[ObjectKey, dict[str, Any]]:
        """The Deployments as the apiserver would show them, status from the processes."""
        live: dict[ObjectKey, dict[str, Any]] = {}
        for name, deployment in self.deployments.items():
            replicas = int(deployment.manifest["spec"].get("replicas", 1))
            ready = replicas * int(self._ready(deployment.current))
            live[("Deployment", name)] = {
                **deployment.manifest,
                "metadata": {**deployment.manifest["metadata"], "generation": deployment.template},
                "status": {
                    "observedGeneration": deployment.template,
                    "replicas": ready + replicas * len(deployment.old),
                    "updatedReplicas": replicas * int(deployment.current is not None),
                    "readyReplicas": ready,
                },
            }
        live.update({("Service", name): manifest for name, manifest in self.services.items()})
        return live

    def _apply(self, manifest: dict[str, Any]) -> None:
        """Create or update one Deployment: a new pod template starts a new pod (surge)."""
        name = manifest["metadata"]["name"]
        known = self.deployments.get(name)
        if known is not None and _identity(known.manifest) == _identity(manifest):
            known.manifest = manifest
            return
        if known is None:
            known = self.deployments[name] = _Deployment(manifest, 1)
        else:
            known.manifest, known.template = manifest, known.template + 1
            if known.current is not None:
                known.old.append(known.current)
        known.current = self._start(manifest)

    def _roll(self) -> list[str]:
        """Stop the old pods of every Deployment whose current pod is ready."""
        stopped: list[str] = []
        for deployment in self.deployments.values():
            if deployment.old and self._ready(deployment.current):
                time.sleep(self.handover_grace)
                old, deployment.old = deployment.old, []  # no longer expected to run
                for process in old:
                    process.stop()
                    stopped.append(process.name)
        return stopped

    def _delete(self, name: str) -> list[str]:
        deployment = self.deployments.pop(name)
        pods = [p for p in (deployment.current, *deployment.old) if p is not None]
        for process in pods:
            process.stop()
        return [p.name for p in pods]

    def check_alive(self) -> None:
        """Raise SchedulerError if every instance of a controller that should run exited."""
        for deployment in list(self.deployments.values()):  # apply() may run in another thread
            for controller in [deployment.current, *list(deployment.old)]:
                code = None if controller is None else controller.process.poll()
                if controller is not None and code is not None and not controller.alive():
                    raise SchedulerError(
                        f"{controller.name} (generation {controller.generation}) exited with "
                        f"code {code}; its log: {controller.log.name}"
                    )

    def close(self) -> None:
        """Stop every controller process and stop listening (an `apply` under way in another
        thread stops at its next pass with SchedulerError)."""
        with self._pass:
            self._closed = True
            for name in list(self.deployments):
                self._delete(name)
        self._subscription.close()
        self.planner.close()

    def _start(self, manifest: dict[str, Any]) -> ControllerProcess:
        """Start the Deployment's pods: its ``replicas`` instances (a, b, ... when more than
        one, as the pod-name suffix names them in a cluster), each with the container's
        arguments and its probes on a free port."""
        replicas = int(manifest["spec"].get("replicas", 1))
        ids = [chr(ord("a") + k) for k in range(replicas)] if replicas > 1 else [""]
        first, *standbys = [self._start_instance(manifest, instance) for instance in ids]
        first.standbys = standbys
        return first

    def _start_instance(self, manifest: dict[str, Any], instance: str) -> ControllerProcess:
        name, generation = _identity(manifest)
        args = list(manifest["spec"]["template"]["spec"]["containers"][0]["args"])
        args[args.index("--http") + 1] = "127.0.0.1:0"  # a pod's own port, here a free one
        if instance:
            args += ["--instance", instance]
        if self.use_sim_time:
            args.append("--use-sim-time")
        self.log_dir.mkdir(parents=True, exist_ok=True)
        suffix = f"-{instance}" if instance else ""
        log = (self.log_dir / f"{name}-g{generation}{suffix}.log").open("wb")
        command = [sys.executable, "-m", "fleet_app.cli.main", *args]
        env = dict(os.environ)
        if self.command_key is not None:
            env[ENV_COMMAND_KEY] = self.command_key.hex()
        process = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT, env=env)
        agents = tuple(int(a) for a in args[args.index("--agent-ids") + 1].split(","))
        self.progress(
            f"started {name}{'#' + instance if instance else ''} (generation {generation}) "
            f"for agents {list(agents)}"
        )
        controller = ControllerProcess(name, agents, generation, process, log, instance)
        self.started.append(controller)
        self.on_start(controller)
        return controller

"""The local scheduler: the operator's plan, run as `fleet cnmpc` processes instead of pods.

What the operator and the planner do in a cluster, on one machine: the same partitioning and
generations (`fleet_operator.plan`, `fleet_operator.generations`), one `fleet cnmpc` process
per controller with the operator's own NMPC arguments, and the assignment on the latched
`/fleet/assignment`. A change is make-before-break, as the operator's surge rollout is:

1. start a process for every controller whose agent set changed (the old one keeps flying);
2. wait until each new process reports ``ready`` at its generation on
   `/fleet/controller_status` (its first valid solution);
3. publish the new assignment: the proxy switches each agent on its new owner's first command;
4. after ``handover_grace`` stop the processes that were replaced or are no longer planned.
"""

from __future__ import annotations

import dataclasses
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

from cnmpc_fleet.command_auth import ENV_COMMAND_KEY
from cnmpc_fleet.contracts import ASSIGNMENT_TOPIC, CONTROLLER_STATUS_TOPIC, cnmpc_argv
from cnmpc_fleet.ros import topics
from cnmpc_fleet.ros.fleet_msgs import Assignment, ControllerAssignment, ControllerStatus
from cnmpc_fleet.ros.transport import Transport
from cnmpc_fleet.spec.model import FleetSpec
from fleet_operator.generations import next_generations
from fleet_operator.partition import Migration
from fleet_operator.plan import make_plan


class SchedulerError(RuntimeError):
    """A controller process died or never became ready; the message says which and why."""


@dataclass
class ControllerProcess:
    """One running `fleet cnmpc`: who it is and its process; with ``spec.replicas > 1`` the
    first instance, the others in ``standbys`` (hot standby: same inputs, warm plans; the proxy
    forwards one instance per agent at a time)."""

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
    """from the request to the assignment being published"""


class LocalScheduler:
    """Run the plan for a changing agent count as local controller processes."""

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
    ) -> None:
        """``command_key``: handed to every controller process ($FLEET_COMMAND_KEY) to
        sign its commands with. ``use_sim_time``: every controller steps on the odometry's
        clock (`fleet cnmpc --use-sim-time`, for a simulation on the stepped clock)."""
        self.command_key = command_key
        self.use_sim_time = use_sim_time
        self.spec = spec
        self.on_start = on_start
        """called with each controller process right after it started (e.g. to cgroup it)"""
        self.fleet = fleet
        self.log_dir = log_dir
        self.ready_timeout = ready_timeout
        self.handover_grace = handover_grace
        self.progress = progress
        self.generation = 0
        self.running: dict[str, ControllerProcess] = {}
        self.started: list[ControllerProcess] = []
        """every process ever started, running or not"""
        self.statuses: dict[tuple[str, int], ControllerStatus] = {}
        self._status_lock = threading.Lock()
        self._assignments = transport.publisher(ASSIGNMENT_TOPIC, Assignment, topics.ASSIGNMENT_QOS)
        self._subscription = transport.subscribe(
            CONTROLLER_STATUS_TOPIC, ControllerStatus, self._on_status, topics.STATUS_QOS
        )

    def _on_status(self, status: ControllerStatus) -> None:
        with self._status_lock:
            self.statuses[(status.controller_id, status.generation)] = status

    def apply(self, agents: int) -> Handover:
        """Make ``agents`` agents (1..agents) flown by the planned controllers."""
        began = time.monotonic()
        previous = {name: c.agents for name, c in self.running.items()}
        plan = make_plan(dataclasses.replace(self.spec, agents=agents), previous or None)
        generations = next_generations(
            self.generation,
            {name: (c.agents, c.generation) for name, c in self.running.items()},
            plan.assignment(),
        )
        changed = [
            c
            for c in plan.controllers
            if c.name not in self.running or self.running[c.name].agents != c.agents
        ]
        fresh: dict[str, ControllerProcess] = {}
        try:
            for c in changed:
                fresh[c.name] = self._start(c.name, c.agents, generations.per_controller[c.name])
            for controller in fresh.values():
                self._wait_ready(controller)
        except BaseException:
            for controller in fresh.values():
                controller.stop()
            raise
        self.generation = generations.fleet
        self._publish(plan.assignment(), generations.per_controller)
        seconds = time.monotonic() - began
        replaced = [self.running[name] for name in fresh if name in self.running]
        retired = [c for name, c in self.running.items() if name not in plan.assignment()]
        self.running = {name: fresh.get(name) or self.running[name] for name in plan.assignment()}
        if replaced or retired:
            time.sleep(self.handover_grace)
        for controller in replaced + retired:
            controller.stop()
        return Handover(
            agents=agents,
            generation=self.generation,
            controllers={n: (c.agents, c.generation) for n, c in self.running.items()},
            started=tuple(fresh),
            stopped=tuple(c.name for c in replaced + retired),
            migrations=plan.migrations,
            seconds=seconds,
        )

    def check_alive(self) -> None:
        """Raise SchedulerError if a running controller process has exited."""
        for controller in self.running.values():
            code = controller.process.poll()
            if code is not None and not controller.alive():
                raise SchedulerError(
                    f"{controller.name} (generation {controller.generation}) exited with code "
                    f"{code}; its log: {controller.log.name}"
                )

    def close(self) -> None:
        """Stop every controller process and stop listening."""
        for controller in self.running.values():
            controller.stop()
        self.running = {}
        self._subscription.close()

    def _start(self, name: str, agents: tuple[int, ...], generation: int) -> ControllerProcess:
        """Start the controller's ``spec.replicas`` instances (instance ids a, b, ... when
        more than one)."""
        replicas = self.spec.replicas
        ids = [chr(ord("a") + k) for k in range(replicas)] if replicas > 1 else [""]
        instances = [self._start_instance(name, agents, generation, i) for i in ids]
        first = instances[0]
        first.standbys = instances[1:]
        return first

    def _start_instance(
        self, name: str, agents: tuple[int, ...], generation: int, instance: str
    ) -> ControllerProcess:
        self.log_dir.mkdir(parents=True, exist_ok=True)
        suffix = f"-{instance}" if instance else ""
        log = (self.log_dir / f"{name}-g{generation}{suffix}.log").open("wb")
        command = [
            sys.executable,
            "-m",
            "fleet_app.cli.main",
            *cnmpc_argv(name, agents, generation, self.spec.nmpc, "127.0.0.1:0", self.use_sim_time),
        ]
        if instance:
            command += ["--instance", instance]
        env = dict(os.environ)
        if self.command_key is not None:
            env[ENV_COMMAND_KEY] = self.command_key.hex()
        process = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT, env=env)
        self.progress(
            f"started {name}{'#' + instance if instance else ''} (generation {generation}) "
            f"for agents {list(agents)}"
        )
        controller = ControllerProcess(name, agents, generation, process, log, instance)
        self.started.append(controller)
        self.on_start(controller)
        return controller

    def _wait_ready(self, controller: ControllerProcess) -> None:
        deadline = time.monotonic() + self.ready_timeout
        key = (controller.name, controller.generation)
        while time.monotonic() < deadline:
            for instance in controller.instances():
                if instance.process.poll() is not None:
                    raise SchedulerError(
                        f"{controller.name} exited with code {instance.process.returncode} "
                        f"before it was ready; its log: {instance.log.name}"
                    )
            with self._status_lock:
                status = self.statuses.get(key)
            if status is not None and status.ready:
                self.progress(f"{controller.name} (generation {controller.generation}) ready")
                return
            time.sleep(0.1)
        raise SchedulerError(
            f"{controller.name} (generation {controller.generation}) not ready after "
            f"{self.ready_timeout:.0f} s; its log: {controller.log.name}"
        )

    def _publish(self, assignment: dict[str, tuple[int, ...]], generations: dict[str, int]) -> None:
        self._assignments.publish(
            Assignment(
                generation=self.generation,
                fleet=self.fleet,
                controllers=[
                    ControllerAssignment(name, list(agents), generations[name])
                    for name, agents in assignment.items()
                ],
            )
        )
        self.progress(
            f"assignment generation {self.generation}: "
            + ", ".join(f"{name} {list(agents)}" for name, agents in assignment.items())
        )

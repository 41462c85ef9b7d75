"""`fleet experiment`: the paper's experiment on this machine, from the robots' side.

What runs where:

* the **robots**: `fleet sim` (MuJoCo, the agent end of the tunnel, the onboard failsafe) in
  their own network namespace, reaching the proxy at the cluster's end of the veth, every
  packet through the emulated cloud link (`robotnet.py`, `link.py`);
* the **cloud side**, in this process's (private) namespace: the proxy (`fleet proxy`, its
  own process, two workers past 10 agents), and one `fleet cnmpc`
  process per planned controller, each in its own cgroup whose CPU quota is the limit Eq. 1
  gives it and the weight of its request, all under one parent weighted by this machine's
  cores (what the kubelet sets up for a node's pods). Controllers are started by the local
  scheduler (`fleet_app/demo/scheduler.py`: the operator's own plan and generations,
  make-before-break); the real-node cluster, where the operator's pods fly the swarm, is not
  part of this runner yet;
* the **mission** (`mission.py`): the fleet grows as in the paper, agents cross in turns,
  then land; references twice a second;
* the **record** (`recorder.py`): tracking error, measured delays, each controller's cgroup
  CPU and solve times; then the Fig. 5 bench (`scheduling_bench.py`) in the same run, the
  figures (`figures.py`) and the checks (`checks.py`).
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import logging
import os
import re
import secrets
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.request
import uuid
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cnmpc_fleet.bench.report import environment
from cnmpc_fleet.contracts import agent_topic
from cnmpc_fleet.ros.msgs import MultiDOFJointTrajectory
from cnmpc_fleet.ros.transport import Publisher, Transport, open_transport
from cnmpc_fleet.spec.model import FleetSpec, ResourceModel
from cnmpc_node.calibrate_limits import NodeGroup, QuotaGroup
from fleet_app.demo.scheduler import ControllerProcess, Handover, LocalScheduler, SchedulerError
from fleet_app.experiment.checks import (
    checks,
    command_gaps,
    failsafe_causes,
    failsafe_events,
    ignored_commands,
    largest_gap,
    missed_cycles,
    switch_anchors,
)
from fleet_app.experiment.cores import cores_lines, migration_cores
from fleet_app.experiment.figures import write_figures
from fleet_app.experiment.link import LinkProfile
from fleet_app.experiment.mission import ExperimentMission
from fleet_app.experiment.record import Migration, Phase
from fleet_app.experiment.recorder import ExperimentRecorder, Watched
from fleet_app.experiment.robotnet import RobotNetConfig, RobotNetwork
from fleet_app.experiment.scheduling_bench import run_bench
from fleet_operator.resources import controller_resources
from mission_planner.references import reference_message

LOG = logging.getLogger("fleet.experiment")


def stop_sim(sim: subprocess.Popen[bytes]) -> None:
    """End a running sim so that it writes its flight record: SIGTERM, which it handles (a
    process started in a non-interactive shell's background ignores SIGINT), then a kill
    after 30 s."""
    if sim.poll() is not None:
        return
    sim.send_signal(signal.SIGTERM)
    try:
        sim.wait(timeout=30)
    except subprocess.TimeoutExpired:
        sim.kill()


FLEET = "experiment"
PROXY_PORT = 9000
REFERENCE_PERIOD = 0.5
LOOP_PERIOD = 0.05
ROBOTS_TIMEOUT = 60.0


@dataclass(frozen=True)
class ExperimentSettings:
    """What one run needs."""

    spec: FleetSpec
    mission: ExperimentMission
    link: LinkProfile
    out_dir: Path
    bench_steps: int = 200
    """paced steps per controller in the Fig. 5 bench; 0 skips it"""
    ready_timeout: float = 180.0
    kill_driver_at: float | None = None
    """mission time [s] at which the controller instance driving agent 1 is SIGKILLed
    (hot standby with ``spec.replicas > 1``); None: no fault"""


class _Cloud:
    """The cloud side's moving parts, so one `close` stops all of them."""

    def __init__(self) -> None:
        self.transports: list[Transport] = []
        self.proxy: subprocess.Popen[bytes] | None = None
        self.scheduler: LocalScheduler | None = None
        self.recorder: ExperimentRecorder | None = None
        self.groups: dict[tuple[str, int], QuotaGroup] = {}
        self.proxy_metrics: tuple[str, int] | None = None
        self.killed: dict[str, Any] | None = None
        """the instance `kill_driver_at` SIGKILLed: mission time, controller, instance, agents"""
        self.node = NodeGroup(float(os.cpu_count() or 1))
        """the node's pods' parent cgroup, weighted by all of this machine's cores"""

    def close(self) -> None:
        if self.recorder is not None:
            self.recorder.close()
        if self.scheduler is not None:
            self.scheduler.close()
        if self.proxy is not None and self.proxy.poll() is None:
            self.proxy.send_signal(signal.SIGTERM)
            try:
                self.proxy.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.proxy.kill()
                self.proxy.wait()
        for transport in self.transports:
            transport.close()
        for group in self.groups.values():
            for _ in range(50):
                try:
                    group.close()
                    break
                except OSError:
                    time.sleep(0.1)
            else:
                LOG.warning("cgroup %s still busy; remove it with rmdir", group.path)
        try:
            self.node.close()
        except OSError:
            LOG.warning("cgroup %s still busy; remove it with rmdir", self.node.name)


def run_experiment(settings: ExperimentSettings, progress: Callable[[str], None]) -> dict[str, Any]:
    """Fly the mission over the emulated link, bench Fig. 5, write record, figures, summary."""
    mission, spec = settings.mission, settings.spec
    mission.validate()
    settings.link.validate()
    out = settings.out_dir
    out.mkdir(parents=True, exist_ok=True)
    key_file = _secret_file(out / "link.key")
    command_key = secrets.token_bytes(32)
    command_key_file = _secret_file(out / "command.key", command_key)
    net_config = RobotNetConfig(name=f"fleet-robots-{uuid.uuid4().hex[:4]}", profile=settings.link)
    cloud = _Cloud()
    handovers: list[tuple[float, Handover]] = []
    failure: str | None = None
    sim: subprocess.Popen[bytes] | None = None
    with RobotNetwork(net_config) as net:
        progress(
            f"robots' namespace {net_config.name}: proxy at {net_config.cluster_address}, "
            f"link {json.dumps(settings.link.as_dict())}"
        )
        try:
            listen = (net_config.cluster_address, PROXY_PORT)
            cloud.proxy_metrics = ("127.0.0.1", _free_tcp_port())
            cloud.proxy = _start_proxy(
                settings, listen, key_file, command_key_file, cloud.proxy_metrics
            )
            planner = open_transport("experiment_planner")
            cloud.transports.append(planner)
            cloud.recorder = ExperimentRecorder(planner, mission)
            cloud.scheduler = LocalScheduler(
                dataclasses.replace(spec, agents=mission.schedule[0]),
                planner,
                FLEET,
                out / "logs",
                ready_timeout=settings.ready_timeout,
                progress=progress,
                on_start=lambda c: _cgroup(c, spec, cloud),
                command_key=command_key,
            )
            sim = net.popen(
                _sim_argv(settings, f"{listen[0]}:{listen[1]}", key_file),
                stdout=(out / "sim.log").open("wb"),
                stderr=subprocess.STDOUT,
            )
            _wait_for_robots(sim, cloud, out / "sim.log")
            try:
                _fly(settings, cloud, planner, sim, progress, handovers)
            except (SchedulerError, ExperimentError) as error:
                if not handovers:
                    raise
                failure = str(error)
                progress(f"mission stopped: {failure}; recording what was flown")
        finally:
            if sim is not None:
                stop_sim(sim)
            cloud.close()
    link_stats = net.link_stats
    bench = {}
    if settings.bench_steps:
        progress("Fig. 5 bench: 3 x 7 against 1 x 21, each controller in its cgroup")
        bench = run_bench(spec.resources, settings.bench_steps, spec.nmpc.horizon, progress)
    assert cloud.recorder is not None
    made = {"robots_namespace": net_config.name, "node_cgroup": cloud.node.name}
    return _finish(
        settings, cloud.recorder, handovers, bench, link_stats, progress, failure, cloud.killed,
        made,
    )  # fmt: skip


def _free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def _secret_file(path: Path, key: bytes | None = None) -> Path:
    """Write a fresh random key (or ``key``) as hex into ``path``, readable by root only."""
    path.unlink(missing_ok=True)
    with os.fdopen(os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600), "w") as f:
        f.write((key or secrets.token_bytes(32)).hex() + "\n")
    return path


def _start_proxy(
    settings: ExperimentSettings,
    listen: tuple[str, int],
    key_file: Path,
    command_key_file: Path,
    metrics: tuple[str, int],
) -> subprocess.Popen[bytes]:
    """Run `fleet proxy` as its own process (as its pod would), two workers past 10 agents."""
    failsafe = settings.spec.failsafe
    workers = 2 if max(settings.mission.schedule) > 10 else 1
    argv = [sys.executable, "-m", "fleet_app.cli.main", "proxy"]
    argv += ["--listen", f"{listen[0]}:{listen[1]}", "--key", str(key_file), "--fleet", FLEET]
    argv += ["--metrics", f"{metrics[0]}:{metrics[1]}", "--workers", str(workers)]
    argv += ["--command-key", str(command_key_file)]
    argv += ["--instance-failover", str(1.5 * settings.spec.nmpc.sampling_time)]
    argv += ["--failsafe-hold-after", str(failsafe.hold_after)]
    argv += ["--failsafe-land-after", str(failsafe.land_after)]
    argv += ["--failsafe-descent-rate", str(failsafe.descent_rate)]
    argv += ["--failsafe-max-command-age", str(failsafe.max_command_age)]
    log = (settings.out_dir / "proxy.log").open("wb")
    return subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT)


def _sim_argv(settings: ExperimentSettings, proxy: str, key_file: Path) -> list[str]:
    formation = settings.mission.formation
    agents = max(settings.mission.schedule)
    return [
        sys.executable,
        "-m",
        "fleet_app.cli.main",
        "sim",
        "--agents",
        str(agents),
        "--proxy",
        proxy,
        "--key",
        str(key_file),
        "--record",
        str(settings.out_dir / "sim-record.npz"),
        "--columns",
        str(formation.columns),
        "--spacing",
        str(formation.spacing),
    ]


def _cgroup(controller: ControllerProcess, spec: FleetSpec, cloud: _Cloud) -> None:
    """Put a new controller process into a cgroup with its Eq. 1 limit and watch its CPU."""
    resources = controller_resources(len(controller.agents), spec.resources)
    limit = resources.limits.millicores / 1000
    group = QuotaGroup(
        limit,
        request_cores=resources.requests.millicores / 1000,
        parent=cloud.node,
        prefix="fleet-pod-",
    )
    group.add(controller.process.pid)
    if controller.instance:  # a second instance (hot standby): its own pod, not watched
        cloud.groups[(f"{controller.name}#{controller.instance}", controller.generation)] = group
        if controller.instance != "a":
            return
    else:
        cloud.groups[(controller.name, controller.generation)] = group
    if cloud.recorder is not None:
        cloud.recorder.watch(
            Watched(
                controller.name,
                controller.generation,
                controller.agents,
                group.usage_seconds,
                limit,
            )
        )


class ExperimentError(RuntimeError):
    """A part of the experiment failed; the message says which and where its log is."""


def _wait_for_robots(sim: subprocess.Popen[bytes], cloud: _Cloud, log: Path) -> None:
    """Wait until the swarm's odometry reaches the cloud side through the emulated link."""
    deadline = time.monotonic() + ROBOTS_TIMEOUT
    assert cloud.recorder is not None
    while cloud.recorder.first_odometry_stamp is None:
        _check_sim(sim, log)
        if time.monotonic() > deadline:
            raise ExperimentError(f"no odometry from the swarm after {ROBOTS_TIMEOUT:.0f} s; {log}")
        time.sleep(0.1)


def _check_sim(sim: subprocess.Popen[bytes], log: Path) -> None:
    if sim.poll() is not None:
        tail = log.read_text(errors="replace").strip().splitlines()[-3:]
        raise ExperimentError(f"the simulator exited ({sim.returncode}): {' | '.join(tail)}")


def _fly(
    settings: ExperimentSettings,
    cloud: _Cloud,
    planner: Transport,
    sim: subprocess.Popen[bytes],
    progress: Callable[[str], None],
    handovers: list[tuple[float, Handover]],
) -> None:
    """Run the mission; append each handover with the mission time it was published at."""
    mission = settings.mission
    scheduler, recorder = cloud.scheduler, cloud.recorder
    assert scheduler is not None and recorder is not None
    progress(f"phase 0: {mission.schedule[0]} agents (controllers start, solvers build)")
    first = scheduler.apply(mission.schedule[0])
    start = time.time()
    recorder.start(start)
    handovers.append((0.0, first))
    errors: list[BaseException] = []
    worker: threading.Thread | None = None
    applied = 0
    publishers: dict[int, Publisher[MultiDOFJointTrajectory]] = {}
    next_reference = next_progress = 0.0

    def change(phase: int) -> None:
        try:
            handover = scheduler.apply(mission.schedule[phase])
            handovers.append((recorder.mission_time(), handover))
        except BaseException as error:
            errors.append(error)

    while (now := recorder.mission_time()) < mission.duration:
        if errors:
            raise errors[0]
        phase = mission.phase(now)
        if phase != applied and (worker is None or not worker.is_alive()):
            progress(f"phase {phase}: {mission.schedule[phase]} agents at t={now:.1f} s")
            worker = threading.Thread(target=change, args=(phase,), daemon=True)
            worker.start()
            applied = phase
        recorder.together = _together(
            {a: n for n, c in scheduler.running.items() for a in c.agents}
        )
        if now >= next_reference:
            _publish(planner, publishers, mission.targets(now, recorder.together))
            next_reference = now + REFERENCE_PERIOD
        if now >= next_progress:
            progress(f"mission t={now:5.1f} s: {len(scheduler.running)} controllers")
            next_progress = now + 5.0
        kill_at = settings.kill_driver_at
        if kill_at is not None and cloud.killed is None and now >= kill_at:
            cloud.killed = _kill_driver(scheduler, cloud, now, progress)
        scheduler.check_alive()
        _check_sim(sim, settings.out_dir / "sim.log")
        time.sleep(LOOP_PERIOD)
    if worker is not None:
        worker.join(timeout=settings.ready_timeout)
    if errors:
        raise errors[0]


DRIVER_METRIC = re.compile(
    r'^fleet_proxy_agent_driver_instance\{agent="(\d+)",instance="([^"]*)"\} 1', re.MULTILINE
)


def _kill_driver(
    scheduler: LocalScheduler, cloud: _Cloud, now: float, progress: Callable[[str], None]
) -> dict[str, Any]:
    """SIGKILL the instance the proxy forwards for agent 1 (from its /metrics)."""
    assert cloud.proxy_metrics is not None
    host, port = cloud.proxy_metrics
    with urllib.request.urlopen(f"http://{host}:{port}/metrics", timeout=5) as response:
        text = response.read().decode()
    drivers = {int(agent): instance for agent, instance in DRIVER_METRIC.findall(text)}
    (controller,) = [c for c in scheduler.running.values() if 1 in c.agents]
    driving = drivers.get(1, "")
    victims = [c for c in controller.instances() if c.instance == driving]
    if not victims or not controller.standbys:
        raise ExperimentError(
            f"--kill-driver-at: no standby instance to fail over to (driver {driving!r}, "
            f"{len(controller.instances())} instance(s)); run with --replicas 2"
        )
    victims[0].process.send_signal(signal.SIGKILL)
    progress(f"t={now:.1f} s: SIGKILLed {controller.name}#{driving}, driving {controller.agents}")
    return {
        "mission_time": round(now, 3),
        "controller": controller.name,
        "instance": driving,
        "agents": list(controller.agents),
    }


def handed_over(
    before: dict[str, tuple[tuple[int, ...], int]], after: dict[str, tuple[tuple[int, ...], int]]
) -> list[int]:
    """Return the agents whose controller process changed: another controller or generation.

    The paper counts both (CNMPC1 -> CNMPC1' when the fleet grows, CNMPC1 -> CNMPC2 for the
    agents that move): either way a new process takes the agent over mid-flight.
    """

    def owners(
        controllers: dict[str, tuple[tuple[int, ...], int]],
    ) -> dict[int, tuple[str, int]]:
        return {a: (name, gen) for name, (agents, gen) in controllers.items() for a in agents}

    old, new = owners(before), owners(after)
    return sorted(a for a in new if a in old and old[a] != new[a])


def _together(owners: dict[int, str]) -> Callable[[int, int], bool]:
    """Return whether one controller flies both agents, by the running assignment."""

    def together(first: int, second: int) -> bool:
        owner = owners.get(first)
        return owner is not None and owner == owners.get(second)

    return together


def _publish(
    planner: Transport,
    publishers: dict[int, Publisher[MultiDOFJointTrajectory]],
    targets: dict[int, tuple[float, float, float]],
) -> None:
    stamp = time.time_ns()
    for agent, target in targets.items():
        if agent not in publishers:
            publishers[agent] = planner.publisher(
                agent_topic(agent, "reference"), MultiDOFJointTrajectory
            )
        publishers[agent].publish(reference_message(agent, target, stamp))


def _finish(
    settings: ExperimentSettings,
    recorder: ExperimentRecorder,
    handovers: list[tuple[float, Handover]],
    bench: dict[str, Any],
    link_stats: dict[str, Any],
    progress: Callable[[str], None],
    failure: str | None = None,
    killed: dict[str, Any] | None = None,
    extra: dict[str, Any] | None = None,
    limits: ResourceModel | None = None,
) -> dict[str, Any]:
    """Assemble the record, draw the figures, run the checks, write the summary (with
    ``extra``'s entries). ``limits``: the Eq. 1-2 constants the controllers' CPU limits came
    from, for the cores check (default: the spec's; the cluster's Fleet has values-local's)."""
    mission, spec, out = settings.mission, settings.spec, settings.out_dir
    record = recorder.record()
    record.phases = [
        Phase(k * mission.phase_seconds, (k + 1) * mission.phase_seconds, count)
        for k, count in enumerate(mission.schedule)
    ]
    record.migrations = [
        Migration(at, h.agents, handed_over(before.controllers, h.controllers))
        for (_, before), (at, h) in itertools.pairwise(handovers)
    ]
    record.scheduling_bench = bench
    record.settings = {
        "schedule": list(mission.schedule),
        "phase_seconds": mission.phase_seconds,
        "land_seconds": mission.land_seconds,
        "link": settings.link.as_dict(),
        "link_emulator": link_stats,
        "agent_max": spec.agent_max,
        "handover_seconds": [round(h.seconds, 3) for _, h in handovers],
        "changes_completed_at": [[h.agents, round(at, 2)] for at, h in handovers],
    }
    (out / "experiment-record.json").write_text(json.dumps(record.to_dict()) + "\n")
    arrays = dict(np.load(out / "sim-record.npz", allow_pickle=False))
    distances = arrays["min_distance"]
    min_distance = float(np.nanmin(distances)) if distances.size else float("nan")
    failsafe = failsafe_events(arrays)
    origin = (recorder.first_odometry_stamp or 0.0) - (recorder.mission_start or 0.0)
    columns = [str(c) for c in arrays["command_columns"]]
    generation = columns.index("generation")
    anchors = [  # each moved agent's own hand-over, not the time the Fleet was seen settled
        switch_anchors(arrays["commands"], generation, m.moved, m.time - origin)
        for m in record.migrations
    ]
    misses = [
        missed_cycles(arrays["commands"], m.moved, at, spec.nmpc.sampling_time)
        for m, at in zip(record.migrations, anchors, strict=True)
    ]
    gaps = [
        command_gaps(arrays["commands"], generation, m.moved, at, spec.nmpc.sampling_time)
        for m, at in zip(record.migrations, anchors, strict=True)
    ]
    causes = failsafe_causes(
        arrays, [m.time - origin for m in record.migrations], mission.flight_seconds - origin
    )
    numbers = write_figures(record, out)
    model = limits if limits is not None else spec.resources
    cores = migration_cores(mission.schedule, spec.agent_max, model, os.cpu_count() or 1)
    summary = {
        "numbers": numbers,
        "min_pairwise_distance_m": round(min_distance, 4),
        "r_safe": spec.nmpc.r_safe,
        "failsafe_events": failsafe,
        "missed_cycles_at_migrations": misses,
        "mission_start_sim_s": round(-origin, 3),
        "handovers_sim_s": [sorted({round(t, 3) for t in at.values()}) for at in anchors],
        "command_gaps_at_migrations": gaps,
        "failsafe_causes": causes,
        "ignored_commands": ignored_commands(arrays),
        "failure": failure,
        "killed_driver": None
        if killed is None
        else {
            **killed,
            "sim_time": round(killed["mission_time"] - origin, 3),
            "missed_cycles": missed_cycles(
                arrays["commands"],
                killed["agents"],
                killed["mission_time"] - origin,
                spec.nmpc.sampling_time,
            ),
            "largest_command_gap_s": round(
                largest_gap(arrays["commands"], killed["agents"], killed["mission_time"] - origin),
                3,
            ),
        },
        "settings": record.settings,
        "cores_check": {**cores, "lines": cores_lines(cores, spec.agent_max)},
        "environment": environment(),
        **(extra or {}),
    }
    flown = [(h.agents, at) for at, h in handovers]
    verdicts = checks(
        record, mission.schedule, flown, min_distance, spec.nmpc.r_safe, failsafe, misses
    )
    verdicts["mission_completed"] = failure is None
    summary["checks"] = verdicts
    (out / "experiment-summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    for line in summary["cores_check"]["lines"]:
        progress(f"CPU limits: {line}")
    progress(f"checks: {summary['checks']}")
    return summary

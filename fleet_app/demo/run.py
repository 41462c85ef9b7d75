"""Run the closed loop on one machine: MuJoCo swarm -> UDP -> proxy -> DDS -> CNMPCs -> back.

Every part is the real one, wired as in a cluster but as local processes and threads:

* the MuJoCo swarm (`sim.runner.SwarmRunner`) on this thread, paced to real time, the
  agent end of the tunnel on real UDP sockets, the onboard failsafe armed;
* the proxy (`udp_proxy.proxy.Proxy`) on its own ROS node, a fresh random link key;
* one `fleet cnmpc` process per controller, run by the local scheduler (the operator's own
  reconcile over an in-memory Fleet, processes for pods, make-before-break) on a thread of
  its own, so a handover never stalls the physics;
* the real mission planner node (`mission_planner.node.PlannerNode`, stepped twice a second
  of mission time): it republishes the Fleet status' assignment and publishes every agent's
  reference; its mission takes off at once, and neighbours cross in turns, one turn in the
  second half of each phase (`Scenario.mission`);
* the scenario decides how many agents fly; agents join the swarm at each phase start.

Mission time 0 is when the first controller has taken its agents over (its start-up,
solver build and first solve come before); the mission clock stands still while a handover
is under way (the old controllers keep flying), so each phase is flown for its full length
by its planned controllers, and the run ends ``scenario.duration`` of mission time later.

Two clocks (``DemoSettings.sim_time``):

* real time (``fleet demo``'s default): the controllers run on the wall clock with their
  solve budget, as in a cluster. The simulation clock still waits for the cloud when an
  agent the cloud flies has heard no command for ``LOCKSTEP_LAG`` of sim time (up to
  ``LOCKSTEP_TIMEOUT`` of wall time), so a busy machine trips no failsafe, but its
  controllers fall back when starved: the flight's quality depends on the machine.
* the stepped clock (``--sim-time``, what the tests use): the physics stop at every control
  tick until every agent the cloud flies has taken the command answering that tick's
  odometry (`sim.runner.SimConfig.cloud_period`); the controllers take their time from the
  odometry stamps and solve to convergence (`fleet cnmpc --use-sim-time`). The closed loop's
  logic is then independent of the machine's speed: a slow machine flies the same mission
  slower, not worse. A controller that really stopped still trips the failsafe once the wait
  times out.

The summary counts the waits either way.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import secrets
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cnmpc_fleet.ros.transport import Transport, open_transport
from cnmpc_fleet.spec.model import FleetSpec
from fleet_app.demo.scenario import Scenario
from fleet_app.demo.scheduler import Handover, LocalScheduler, SchedulerError
from fleet_app.demo.summary import PhaseResult, summarise
from mission_planner.formation import Point
from sim.agent import AgentConfig
from sim.recorder import Recorder
from sim.runner import SimConfig, SwarmRunner, run_paced
from sim.udp import UdpLinks
from udp_proxy.proxy import Proxy
from udp_proxy.settings import ProxySettings

LOG = logging.getLogger("fleet.demo")
FLEET = "demo"
REFERENCE_PERIOD = 0.5
"""Simulated seconds between the planner's steps (the references of every agent)."""
PROGRESS_PERIOD = 2.0
RECORD_RATE = 50.0
LOCKSTEP_LAG = 0.25
"""Sim seconds without a command after which the sim waits for the cloud (holdAfter is 0.5)."""
LOCKSTEP_TIMEOUT = 60.0
"""Wall seconds the sim waits at most; after that the failsafe acts as on a real robot."""


@dataclass(frozen=True)
class DemoSettings:
    """What one demo run needs."""

    spec: FleetSpec
    scenario: Scenario
    out_dir: Path
    ready_timeout: float = 120.0
    sim_time: bool = False
    """the stepped clock (module doc) instead of real time"""


class _Mission:
    """The state the sim thread and the scheduler thread share (under one lock)."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.start: float | None = None
        """sim time of mission time 0, stamped by the sim thread once `taken_over` is set"""
        self.taken_over = threading.Event()
        self.phase = 0
        self.paused_at: float | None = None
        """sim time at which the mission clock stopped for a handover, while it lasts"""
        self.paused_total = 0.0
        """sim seconds the mission clock stood still for handovers before"""
        self.lockstep_waits = 0
        self.lockstep_wall_s = 0.0
        self.lockstep_timeouts = 0
        self.handovers: list[Handover] = []
        self.error: BaseException | None = None
        self.done = threading.Event()
        self.now = 0.0
        """mission time [s] as the sim thread last computed it (0 before mission time 0)"""

    def clock_ns(self) -> int:
        """The mission clock for the planner: it times the crossing turns."""
        with self.lock:
            return round(max(self.now, 0.0) * 1e9)


def run_demo(settings: DemoSettings, progress: Callable[[str], None]) -> dict[str, Any]:
    """Fly the mission; write the record, a plot and a summary into ``settings.out_dir``."""
    scenario = settings.scenario
    scenario.validate()
    settings.out_dir.mkdir(parents=True, exist_ok=True)
    key = secrets.token_bytes(32)
    command_key = secrets.token_bytes(32)
    """The controllers sign their commands with it; the proxy forwards only what verifies."""
    transports: list[Transport] = []
    scheduler: LocalScheduler | None = None
    proxy: Proxy | None = None
    runner: SwarmRunner | None = None
    try:
        proxy_node = open_transport("fleet_udp_proxy")
        transports.append(proxy_node)
        proxy_settings = ProxySettings(
            ("127.0.0.1", 0),
            None,
            None,
            FLEET,
            failsafe=settings.spec.failsafe,
            command_key=command_key,
        )
        proxy = Proxy(proxy_settings, key, proxy_node).start()
        capacity = max(scenario.schedule)
        config = SimConfig(
            capacity=capacity,
            columns=scenario.formation.columns,
            spacing=scenario.formation.spacing,
            record_rate=RECORD_RATE,
            cloud_period=settings.spec.nmpc.sampling_time if settings.sim_time else 0.0,
            cloud_timeout=LOCKSTEP_TIMEOUT,
            agent=AgentConfig(failsafe=settings.spec.failsafe),
        )
        recorder = Recorder(capacity, trajectory_every=config.steps_per(RECORD_RATE))
        runner = SwarmRunner(config, scenario.agents(0), UdpLinks(proxy.address), key, recorder)
        mission = _Mission()
        planner = open_transport("mission_planner")
        transports.append(planner)
        scheduler = LocalScheduler(
            dataclasses.replace(settings.spec, agents=scenario.schedule[0]),
            planner,
            FLEET,
            settings.out_dir / "logs",
            ready_timeout=settings.ready_timeout,
            progress=progress,
            command_key=command_key,
            use_sim_time=settings.sim_time,
            mission=scenario.mission(),
            mission_clock_ns=mission.clock_ns,
        )
        worker = threading.Thread(
            target=_schedule, args=(scheduler, scenario, mission, progress), daemon=True
        )
        worker.start()
        phases = _fly(runner, scenario, scheduler, mission, settings.sim_time, progress)
        mission.done.set()
        worker.join(timeout=settings.ready_timeout)
        if mission.error is not None:
            raise mission.error
        if settings.sim_time:
            stepped = runner.lockstep
            lockstep = {
                "clock": "sim",
                "waits": stepped.waits,
                "wall_seconds": round(stepped.wall_seconds, 3),
                "timeouts": stepped.timeouts,
            }
        else:
            lockstep = {
                "clock": "real",
                "waits": mission.lockstep_waits,
                "wall_seconds": round(mission.lockstep_wall_s, 3),
                "timeouts": mission.lockstep_timeouts,
            }
        return summarise(
            settings,
            runner,
            recorder,
            proxy.snapshot(),
            scheduler,
            mission.handovers,
            phases,
            lockstep,
        )
    finally:
        if scheduler is not None:
            scheduler.close()
        if runner is not None:
            runner.close()
        if proxy is not None:
            proxy.close()
        for transport in transports:
            transport.close()


def _schedule(
    scheduler: LocalScheduler,
    scenario: Scenario,
    mission: _Mission,
    progress: Callable[[str], None],
) -> None:
    """The scheduler thread: start phase 0, then follow the phase the sim thread reports."""
    try:
        applied = -1
        while not mission.done.is_set():
            with mission.lock:
                phase = mission.phase
            if phase != applied:
                progress(f"phase {phase}: {scenario.schedule[phase]} agents")
                handover = scheduler.apply(scenario.schedule[phase])
                applied = phase
                with mission.lock:
                    mission.handovers.append(handover)
                mission.taken_over.set()
            scheduler.check_alive()
            mission.done.wait(0.1)
    except (SchedulerError, OSError) as error:
        with mission.lock:
            mission.error = error
        mission.done.set()


def _fly(
    runner: SwarmRunner,
    scenario: Scenario,
    scheduler: LocalScheduler,
    mission: _Mission,
    sim_time: bool,
    progress: Callable[[str], None],
) -> list[PhaseResult]:
    """The sim thread: physics, joins and leaves, the planner's steps, phase bookkeeping."""
    phases: list[PhaseResult] = []
    next_reference = 0.0
    next_progress = 0.0

    def mission_time() -> float | None:
        with mission.lock:
            if mission.start is None and mission.taken_over.is_set():
                mission.start = runner.time
                progress(f"mission time 0 at sim time {runner.time:.1f} s")
            if mission.start is None:
                return None
            if mission.paused_at is not None and len(mission.handovers) > mission.phase:
                mission.paused_total += runner.time - mission.paused_at
                mission.paused_at = None
            now = runner.time if mission.paused_at is None else mission.paused_at
            mission.now = now - mission.start - mission.paused_total
            return mission.now

    def between_ticks() -> None:
        nonlocal next_reference, next_progress
        now = mission_time()
        time_in = -1.0 if now is None else now
        phase = scenario.phase(time_in)
        with mission.lock:
            if phase != mission.phase:
                targets = scheduler.planner_targets()
                phases.append(_phase_result(runner, scenario, mission.phase, time_in, targets))
                mission.phase = phase
                mission.paused_at = runner.time
        _resize(runner, scenario.agents(phase))
        waited = None if sim_time else _wait_for_the_cloud(runner)
        if waited is not None:
            with mission.lock:
                mission.lockstep_waits += 1
                mission.lockstep_wall_s += waited
                mission.lockstep_timeouts += waited > LOCKSTEP_TIMEOUT
        if runner.time >= next_reference:
            scheduler.step_planner()
            next_reference = runner.time + REFERENCE_PERIOD
        if runner.time >= next_progress:
            progress(_progress_line(runner, time_in))
            next_progress = runner.time + PROGRESS_PERIOD

    def should_stop() -> bool:
        now = mission_time()
        return mission.done.is_set() or (now is not None and now >= scenario.duration)

    run_paced(runner, None, 1.0, between_ticks, should_stop, catch_up=not sim_time)
    final = mission_time()
    if final is not None and final >= scenario.duration:
        targets = scheduler.planner_targets()
        phases.append(_phase_result(runner, scenario, len(scenario.schedule) - 1, final, targets))
    return phases


def _wait_for_the_cloud(runner: SwarmRunner) -> float | None:
    """Hold the sim clock while the cloud lags (see the module doc); return the wall seconds
    waited, or None when it did not wait."""
    if runner.command_silence() < LOCKSTEP_LAG:
        return None
    began = time.monotonic()
    while runner.command_silence() >= LOCKSTEP_LAG:
        if time.monotonic() - began > LOCKSTEP_TIMEOUT:
            LOG.warning("the cloud did not answer for %.0f s of wall time", LOCKSTEP_TIMEOUT)
            break
        time.sleep(0.002)
        runner.receive_commands()
    return time.monotonic() - began


def _resize(runner: SwarmRunner, agents: tuple[int, ...]) -> None:
    for agent_id in agents:
        if agent_id not in runner.agents:
            runner.join(agent_id)
    for agent_id in list(runner.agents):
        if agent_id not in agents:
            runner.leave(agent_id)


def _phase_result(
    runner: SwarmRunner,
    scenario: Scenario,
    phase: int,
    mission_time: float,
    targets: dict[int, Point],
) -> PhaseResult:
    """Where every agent of ``phase`` is at its end, against the target the planner published
    last (infinitely far for an agent it gave none)."""
    positions = runner.swarm.state().positions
    errors = {
        agent_id: float(np.linalg.norm(positions[agent_id - 1] - np.array(targets[agent_id])))
        if agent_id in targets
        else math.inf
        for agent_id in scenario.agents(phase)
    }
    return PhaseResult(phase, scenario.schedule[phase], mission_time, errors)


def _progress_line(runner: SwarmRunner, mission_time: float) -> str:
    status = runner.status()
    modes: dict[str, int] = {}
    for agent in status["agents"].values():
        modes[agent["mode"]] = modes.get(agent["mode"], 0) + 1
    clock = "starting" if mission_time < 0 else f"mission t={mission_time:5.1f} s"
    return f"{clock} | sim t={runner.time:5.1f} s | agents by mode: {modes}"

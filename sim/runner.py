"""The simulation loop: physics, onboard control and the agents' tunnel ends, stepped together.

Rates (sim/README.md): physics and the attitude controller at ``physics_rate`` (500 Hz, as
the Crazyflie's attitude loop), the failsafe and the onboard position loop at
``control_rate`` (100 Hz), odometry out at ``odometry_rate`` (50 Hz) and link reports at
``link_report_rate`` (5 Hz) per agent; the links are polled every physics step, so a
command is flown from the step after it arrives.
`SwarmRunner.step` advances one physics step as fast as it can; `run_paced` paces it to
the wall clock. All timing decisions use the simulation clock; the wall clock only stamps
frames (for the delay measurements) and paces the loop.

The stepped clock (``SimConfig.cloud_period`` > 0): every frame is stamped with the
simulation's time instead of the wall clock, and at every control tick of the cloud
(``k * cloud_period``) the physics stop right after that tick's odometry went out, until
every agent the cloud flies (NOMINAL) has taken a command answering it, or ``cloud_timeout``
wall seconds passed (then the failsafe acts on the simulation's clock, as on a robot whose
cloud died). With controllers that step on the odometry (`fleet cnmpc --use-sim-time`) the
closed loop is then the same on any machine: a slow one flies it slower, not worse.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sim.agent import Agent, AgentConfig, AgentState, AgentStats, AppliedCommand, yaw_of
from sim.attitude import AttitudeController
from sim.failsafe import Mode, Transition
from sim.links import Links
from sim.metrics import min_pairwise_distance
from sim.position import AttitudeCommand
from sim.recorder import Recorder
from sim.swarm import Grid, Swarm, SwarmState
from udp_proxy.wire import DropCounters, HelloState

LOG = logging.getLogger(__name__)
CATCH_UP_SLACK = 0.05
"""Wall seconds behind which `run_paced` without ``catch_up`` stops trying to make up."""


class SimConfigError(ValueError):
    """A simulation setting is out of its allowed range; the message names the field."""


@dataclass(frozen=True)
class SimConfig:
    """Rates, layout and onboard settings of one simulation."""

    physics_rate: float = 500.0
    """Hz, physics and attitude-controller rate."""
    control_rate: float = 100.0
    """Hz, failsafe and onboard position-loop rate; must divide physics_rate."""
    odometry_rate: float = 50.0
    """Hz, odometry frames per agent; must divide physics_rate."""
    link_report_rate: float = 5.0
    """Hz, link-report frames per agent (what the downlink delivered); must divide
    physics_rate, or 0 for none."""
    spacing: float = 1.5
    """m, distance between neighbouring start positions on the grid; at least 1.5 m, so the
    swarm starts well clear of the NMPC's default r_safe (0.8 m) between any two agents."""
    columns: int = 5
    """Start positions per grid row."""
    capacity: int = 0
    """Agent slots compiled up front (0: as many as initial agents); more recompile."""
    record_rate: float = 0.0
    """Hz of the recorded trajectories (0: physics rate); separation is always at physics rate."""
    cloud_period: float = 0.0
    """s, the cloud's control period for the stepped clock (module doc); a multiple of the
    odometry period; 0: real time, the physics never wait."""
    cloud_timeout: float = 60.0
    """wall s the stepped clock waits at most for one tick's commands."""
    agent: AgentConfig = field(default_factory=AgentConfig)

    def validate(self) -> None:
        """Raise SimConfigError naming the first field outside its range."""
        _require(10.0 <= self.physics_rate <= 10_000.0, "physics_rate", "10..10000 Hz")
        for name in ("control_rate", "odometry_rate"):
            _require(
                self._divides(getattr(self, name)),
                name,
                f"a divisor of physics_rate ({self.physics_rate} Hz)",
            )
        reports = self.link_report_rate
        _require(
            reports == 0 or self._divides(reports),
            "link_report_rate",
            f"0 or a divisor of physics_rate ({self.physics_rate} Hz)",
        )
        _require(1.5 <= self.spacing <= 100.0, "spacing", "1.5..100 m")
        _require(1 <= self.columns <= 10_000, "columns", "1..10000")
        _require(0 <= self.capacity <= 10_000, "capacity", "0..10000")
        _require(0.0 <= self.record_rate <= self.physics_rate, "record_rate", "0..physics_rate Hz")
        period = self.cloud_period
        ticks = period * self.odometry_rate
        _require(
            period == 0.0 or (0.0 < period <= 10.0 and abs(ticks - round(ticks)) < 1e-9),
            "cloud_period",
            f"0 or a multiple of the odometry period ({1.0 / self.odometry_rate} s) up to 10 s",
        )
        _require(0.0 < self.cloud_timeout <= 3600.0, "cloud_timeout", "0..3600 s")

    def _divides(self, rate: float) -> bool:
        ratio = self.physics_rate / rate if rate > 0 else math.nan
        return 0 < rate <= self.physics_rate and abs(ratio - round(ratio)) < 1e-9

    def steps_per(self, rate: float) -> int:
        """Return how many physics steps one period at ``rate`` lasts."""
        return round(self.physics_rate / rate)


@dataclass
class LockstepStats:
    """How the stepped clock waited for the cloud."""

    ticks: int = 0
    """control ticks at which some agent was flown by the cloud"""
    waits: int = 0
    """ticks at which a command had not arrived yet when the odometry went out"""
    wall_seconds: float = 0.0
    timeouts: int = 0
    """ticks given up after ``cloud_timeout`` (a controller that stopped answering)"""


def _require(condition: bool, name: str, allowed: str) -> None:
    if not condition:
        raise SimConfigError(f"{name}: must be {allowed}")


class SwarmRunner:
    """The agents, their physics and their links, stepped at physics rate."""

    def __init__(
        self,
        config: SimConfig,
        agent_ids: Iterable[int],
        links: Links,
        key: bytes,
        recorder: Recorder | None = None,
        clock_ns: Callable[[], int] = time.time_ns,
    ):
        config.validate()
        ids = sorted(set(agent_ids))
        self.config = config
        self.links = links
        self.recorder = recorder
        self._key = key
        self._clock_ns = self._sim_clock_ns if config.cloud_period > 0 else clock_ns
        self.lockstep = LockstepStats()
        capacity = max(config.capacity, ids[-1] if ids else 1)
        self.swarm = Swarm(
            capacity,
            Grid(config.spacing, config.columns),
            config.physics_rate,
            config.agent.model.drag,
        )
        self.attitude = AttitudeController()
        self.agents: dict[int, Agent] = {}
        self.drops: dict[int, DropCounters] = {}
        self.ignored: dict[int, AgentStats] = {}
        self._setpoints = np.zeros((capacity, 4))
        self._armed = np.zeros(capacity, dtype=bool)
        self._control_every = config.steps_per(config.control_rate)
        self._odometry_every = config.steps_per(config.odometry_rate)
        self._report_every = (
            config.steps_per(config.link_report_rate) if config.link_report_rate else 0
        )
        period = config.cloud_period
        self._cloud_every = round(period * config.physics_rate) if period else 0
        self._steps = 0
        if recorder is not None:
            recorder.resize(capacity)
        for agent_id in ids:
            self.join(agent_id)

    @property
    def time(self) -> float:
        """Return the simulation time [s]."""
        return self.swarm.time

    @property
    def control_every(self) -> int:
        """Return the physics steps per control tick."""
        return self._control_every

    def join(self, agent_id: int | None = None) -> int:
        """Add an agent (default: the lowest free id) on the ground at its start position."""
        if agent_id is None:
            agent_id = next(i for i in range(1, len(self.agents) + 2) if i not in self.agents)
        if agent_id < 1 or agent_id in self.agents:
            raise ValueError(
                f"agent {agent_id} cannot join: "
                + ("already flying" if agent_id in self.agents else "ids start at 1")
            )
        if self.swarm.ensure_capacity(agent_id):
            self._resize(self.swarm.capacity)
        self.swarm.activate(agent_id)
        agent = Agent(agent_id, self._key, self.config.agent, self._clock_ns)
        agent.receiver.counters = self.drops.setdefault(agent_id, DropCounters())
        agent.stats = self.ignored.setdefault(agent_id, AgentStats())
        self.agents[agent_id] = agent
        self.links.open(agent_id)
        self.links.send(agent_id, agent.hello(HelloState.JOIN))
        self._event(agent_id, "join", "")
        return agent_id

    def leave(self, agent_id: int) -> None:
        """Remove a flying agent: it says goodbye, its link closes, its body is parked."""
        agent = self.agents.pop(agent_id, None)
        if agent is None:
            raise ValueError(f"agent {agent_id} cannot leave: not flying")
        self.links.send(agent_id, agent.hello(HelloState.LEAVE))
        self.links.close(agent_id)
        self.swarm.deactivate(agent_id)
        self._armed[agent_id - 1] = False
        self._event(agent_id, "leave", "")

    def step(self) -> None:
        """Advance everything by one physics step."""
        state = self.swarm.sense()
        self._handle_datagrams(state)
        if self._steps % self._control_every == 0:
            self._control_tick(state)
        if self._steps % self._odometry_every == 0:
            self._send_odometry(state)
        if self._cloud_every and self._steps % self._cloud_every == 0:
            self._await_cloud(state)
        if self._report_every and self._steps % self._report_every == 0:
            for agent_id, agent in self.agents.items():
                self.links.send(agent_id, agent.link_report())
        if self.recorder is not None:
            active = self.swarm.active
            self.recorder.sample(
                self.time,
                state.positions,
                state.quaternions,
                active,
                min_pairwise_distance(state.positions[active]),
            )
        self.swarm.actuate(
            self.attitude.rotor_thrusts(
                state.rotations, state.angular_velocities, self._setpoints, self._armed
            )
        )
        self._steps += 1

    def _sim_clock_ns(self) -> int:
        """The stepped clock's stamps: the physics steps taken, in nanoseconds."""
        return round(self._steps * 1e9 / self.config.physics_rate)

    def _await_cloud(self, state: SwarmState) -> None:
        """Hold the physics until every NOMINAL agent took a command answering the odometry
        it just sent (see the module doc)."""
        waiting = self._unanswered()
        if not waiting and not self._cloud_flown():
            return
        self.lockstep.ticks += 1
        if not waiting:
            return
        self.lockstep.waits += 1
        began = time.monotonic()
        while waiting:
            if time.monotonic() - began > self.config.cloud_timeout:
                self.lockstep.timeouts += 1
                LOG.warning(
                    "t=%.3f no command for agents %s after %.0f s of wall time",
                    self.time,
                    waiting,
                    self.config.cloud_timeout,
                )
                break
            time.sleep(0.0005)
            self._handle_datagrams(state)
            waiting = self._unanswered()
        self.lockstep.wall_seconds += time.monotonic() - began

    def _cloud_flown(self) -> list[int]:
        return [i for i, agent in self.agents.items() if agent.mode is Mode.NOMINAL]

    def _unanswered(self) -> list[int]:
        """NOMINAL agents whose command answers no odometry as new as the last one sent."""
        return [
            agent_id
            for agent_id in self._cloud_flown()
            if not self.agents[agent_id].answered_latest_odometry()
        ]

    def receive_commands(self) -> None:
        """Take in the commands that arrived, without advancing the simulation clock."""
        self._handle_datagrams(self.swarm.sense())

    def command_silence(self) -> float:
        """Sim seconds since the last valid command of the agent the cloud flies that heard
        from it longest ago (0 when the cloud flies none)."""
        silences = [
            self.time - agent.failsafe.last_valid
            for agent in self.agents.values()
            if agent.mode is Mode.NOMINAL and agent.failsafe.last_valid is not None
        ]
        return max(silences, default=0.0)

    def run_for(self, seconds: float) -> None:
        """Step as fast as possible for ``seconds`` of simulation time."""
        for _ in range(round(seconds * self.config.physics_rate)):
            self.step()

    def status(self) -> dict[str, Any]:
        """Return a JSON-ready summary: time, and each agent's mode, position and drops."""
        state = self.swarm.state()
        return {
            "time": round(self.time, 4),
            "agents": {
                str(agent_id): {
                    "mode": agent.mode.value,
                    "position": [round(v, 3) for v in state.positions[agent_id - 1].tolist()],
                    "dropped": agent.receiver.counters.total(),
                }
                for agent_id, agent in sorted(self.agents.items())
            },
        }

    def close(self) -> None:
        """Close every link."""
        self.links.shutdown()

    def _handle_datagrams(self, state: SwarmState) -> None:
        for agent_id, datagram in self.links.receive():
            agent = self.agents.get(agent_id)
            if agent is None:
                continue
            applied, transition = agent.receive(datagram, self.time)
            if applied is not None:
                self._on_command(agent, applied, transition, state)

    def _on_command(
        self,
        agent: Agent,
        applied: AppliedCommand,
        transition: Transition | None,
        state: SwarmState,
    ) -> None:
        if self.recorder is not None:
            self.recorder.command(applied)
        if transition is not None:
            self._mode_event(agent.agent_id, transition)
        self._fly(agent, state)

    def _control_tick(self, state: SwarmState) -> None:
        """Run the failsafes; only agents the onboard position loop flies need a new setpoint,
        the others keep the command set when it arrived."""
        for agent_id, agent in self.agents.items():
            transitions = agent.update(self.time, _row(state.positions, agent_id))
            for transition in transitions:
                self._mode_event(agent_id, transition)
            if transitions or agent.mode in (Mode.HOLD, Mode.LAND):
                self._fly(agent, state)

    def _fly(self, agent: Agent, state: SwarmState) -> None:
        slot = agent.agent_id - 1
        command: AttitudeCommand | None
        if agent.mode is Mode.NOMINAL:
            command = agent.cloud_setpoint()
        else:
            command = agent.setpoint(
                _row(state.positions, agent.agent_id),
                _row(state.velocities, agent.agent_id),
                yaw_of(_quaternion(state.quaternions, agent.agent_id)),
            )
        self._armed[slot] = command is not None
        if command is not None:
            self._setpoints[slot] = (command.roll, command.pitch, command.yaw_rate, command.thrust)

    def _send_odometry(self, state: SwarmState) -> None:
        for agent_id, agent in self.agents.items():
            report = AgentState(
                _row(state.positions, agent_id),
                _row(state.velocities, agent_id),
                _quaternion(state.quaternions, agent_id),
                _row(state.angular_velocities, agent_id),
            )
            self.links.send(agent_id, agent.odometry(report, self.time))

    def _resize(self, capacity: int) -> None:
        grow = capacity - len(self._armed)
        self._setpoints = np.vstack((self._setpoints, np.zeros((grow, 4))))
        self._armed = np.concatenate((self._armed, np.zeros(grow, dtype=bool)))
        if self.recorder is not None:
            self.recorder.resize(capacity)
        LOG.info("swarm model recompiled for %d agent slots", capacity)

    def _mode_event(self, agent_id: int, transition: Transition) -> None:
        detail = f"{transition.previous.value}->{transition.mode.value}"
        log = LOG.warning if transition.mode in (Mode.HOLD, Mode.LAND) else LOG.info
        log("t=%.3f agent %d: %s", transition.time, agent_id, detail)
        if self.recorder is not None:
            self.recorder.event(transition.time, agent_id, "mode", detail)

    def _event(self, agent_id: int, kind: str, detail: str) -> None:
        LOG.info("t=%.3f agent %d: %s", self.time, agent_id, kind)
        if self.recorder is not None:
            self.recorder.event(self.time, agent_id, kind, detail)


def _row(array: np.ndarray, agent_id: int) -> tuple[float, float, float]:
    x, y, z = array[agent_id - 1].tolist()
    return x, y, z


def _quaternion(array: np.ndarray, agent_id: int) -> tuple[float, float, float, float]:
    w, x, y, z = array[agent_id - 1].tolist()
    return w, x, y, z


def run_paced(
    runner: SwarmRunner,
    duration: float | None,
    speed: float,
    between_ticks: Callable[[], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
    catch_up: bool = True,
) -> None:
    """Run ``duration`` sim seconds (None: until stopped), ``speed`` times the wall clock.

    ``speed`` 0 runs as fast as possible. ``between_ticks`` runs once per control tick (the
    control socket's poll); ``should_stop`` is asked as often and ends the run early.
    ``catch_up`` False: time the simulation lost (waiting for the cloud on the stepped
    clock) is not made up by running faster afterwards.
    """
    steps = None if duration is None else round(duration * runner.config.physics_rate)
    start_sim, start_wall = runner.time, time.monotonic()
    done = 0
    while steps is None or done < steps:
        runner.step()
        done += 1
        if done % runner.control_every:
            continue
        if between_ticks is not None:
            between_ticks()
        if should_stop is not None and should_stop():
            return
        if speed > 0:
            ahead = (runner.time - start_sim) / speed - (time.monotonic() - start_wall)
            if ahead > 0:
                time.sleep(ahead)
            elif not catch_up and ahead < -CATCH_UP_SLACK:
                start_sim, start_wall = runner.time, time.monotonic()

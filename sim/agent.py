"""The agent end of the tunnel: what flies on each vehicle between its radio and its motors.

An agent turns its state into authenticated odometry frames, verifies incoming command
frames (tag, replay window, addressed to it), keeps the newest command of the newest
assignment generation, and asks its failsafe who flies: the cloud's command, the onboard
position loop (HOLD, LAND) or nobody (DISARMED). It also measures the downlink (which
commands arrived, their round trip) and reports it in link-report frames, since the proxy
cannot see that side of the link. Pure: datagrams in, datagrams out, the
caller owns the sockets and the clocks.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from cnmpc_fleet.spec.model import AttitudeModel, FailsafeSpec, InputBounds
from sim.failsafe import Failsafe, Mode, Transition
from sim.position import AttitudeCommand, PositionGains, track
from udp_proxy.wire import (
    DEFAULT_WINDOW,
    CommandFrame,
    FailsafeFrame,
    FrameType,
    HelloFrame,
    HelloState,
    LinkReportFrame,
    OdometryFrame,
    Receiver,
    ReplayWindow,
    SequenceCounter,
    encode,
    initial_sequence,
)

Vector3 = tuple[float, float, float]
Quaternion = tuple[float, float, float, float]
SENT_TIMES_KEPT = 256
"""Recent odometry send times an agent keeps (5 s at 50 Hz) to age the answers."""


@dataclass(frozen=True)
class AgentConfig:
    """Settings every agent of a simulation shares, defaulting to the Fleet spec's."""

    failsafe: FailsafeSpec = field(default_factory=FailsafeSpec)
    bounds: InputBounds = field(default_factory=InputBounds)
    model: AttitudeModel = field(default_factory=AttitudeModel)
    gains: PositionGains = field(default_factory=PositionGains)
    replay_window: int = DEFAULT_WINDOW
    touchdown_height: float = 0.04


@dataclass(frozen=True)
class AppliedCommand:
    """A command the agent took over, with the delays it measured on arrival [s]."""

    time: float
    frame: CommandFrame
    round_trip: float
    """Network round trip, odometry out and command back, less the cloud's compute time."""
    age: float
    """From the odometry the command was computed from to the command's arrival (tau)."""


@dataclass
class AgentStats:
    """Verified commands the agent did not fly (or, ``stale_answer``, did not count as
    valid), by reason."""

    superseded: int = 0
    """Older than the command already flown (UDP reordering)."""
    stale_generation: int = 0
    """From an assignment generation older than the current one (a controller migrated)."""
    stale_echo: int = 0
    """Echoing no odometry this agent sent since it joined: a replay from an earlier session,
    which the fresh replay window of a (re)joined agent cannot recognise on its own."""
    stale_answer: int = 0
    """Answering odometry older than ``max_command_age`` on arrival (a dead uplink, a stalled
    cloud): flown in normal flight, since it answers newer odometry than the command it
    replaces, but not valid, so it does not put off the failsafe."""


@dataclass
class DownlinkMeter:
    """What the agent saw of the downlink since it joined: the content of its link reports.

    The proxy numbers its commands to each agent consecutively, so every sequence between
    the first command received and the highest one was expected; a reordered command fills
    its gap instead of adding one, and a jump of more than ``max_gap`` (a restarted proxy
    numbering from its clock) starts a new span instead of counting millions as lost.
    """

    max_gap: int = DEFAULT_WINDOW
    received: int = 0
    expected: int = 0
    highest: int | None = None
    last_sequence: int = 0
    round_trip_ns: int = 0
    downlink_ns: int = 0

    def on_command(self, sequence: int, round_trip_ns: int, downlink_ns: int) -> None:
        """Count one verified command of this session and keep its delays."""
        self.received += 1
        if self.highest is None or sequence > self.highest + self.max_gap:
            self.expected += 1
            self.highest = sequence
        elif sequence > self.highest:
            self.expected += sequence - self.highest
            self.highest = sequence
        self.last_sequence = sequence
        self.round_trip_ns = round_trip_ns
        self.downlink_ns = downlink_ns


@dataclass(frozen=True)
class AgentState:
    """One agent's state as its onboard estimator would report it."""

    position: Vector3
    velocity: Vector3
    orientation: Quaternion
    angular_velocity: Vector3


class Agent:
    """One vehicle's tunnel endpoint, command arbitration and failsafe."""

    def __init__(
        self,
        agent_id: int,
        key: bytes,
        config: AgentConfig | None = None,
        clock_ns: Callable[[], int] | None = None,
    ):
        self.agent_id = agent_id
        self.config = config or AgentConfig()
        self._key = key
        self._clock_ns = clock_ns or time.time_ns
        self.receiver = Receiver(
            key,
            expect=frozenset({FrameType.COMMAND, FrameType.FAILSAFE}),
            agent_id=agent_id,
            window=ReplayWindow(self.config.replay_window),
        )
        self.failsafe = Failsafe(self.config.failsafe, self.config.touchdown_height)
        self.stats = AgentStats()
        self.downlink = DownlinkMeter(self.config.replay_window)
        self.command: CommandFrame | None = None
        self.failsafe_updates = 0
        """Times the proxy's failsafe frame changed this agent's failsafe settings."""
        self._sequence = SequenceCounter(initial_sequence(self._clock_ns()))
        self._session_start = self._sequence.next_value
        self._sent_at: dict[int, float] = {}
        """failsafe-clock time each recent odometry sequence was sent at"""
        self.last_odometry_sequence: int | None = None
        """sequence of the odometry frame sent last (None before the first)"""

    def odometry(self, state: AgentState, now: float | None = None) -> bytes:
        """Return the authenticated odometry frame reporting ``state`` now.

        ``now``: the failsafe clock's time (sim time), kept to measure the age of the
        commands that answer this frame on the clock the failsafe runs on.
        """
        if now is not None:
            self._sent_at[self._sequence.next_value] = now
            while len(self._sent_at) > SENT_TIMES_KEPT:
                del self._sent_at[next(iter(self._sent_at))]
        self.last_odometry_sequence = self._sequence.next_value
        frame = OdometryFrame(
            self.agent_id,
            self._sequence.take(),
            self._clock_ns(),
            state.position,
            state.velocity,
            state.orientation,
            state.angular_velocity,
        )
        return encode(frame, self._key)

    def answered_latest_odometry(self) -> bool:
        """Say whether the command being flown answers the odometry sent last."""
        latest = self.last_odometry_sequence
        return self.command is not None and (latest is None or self.command.odom_sequence >= latest)

    def hello(self, state: HelloState) -> bytes:
        """Return the authenticated hello frame announcing a join or a leave."""
        return encode(
            HelloFrame(self.agent_id, self._sequence.take(), self._clock_ns(), state), self._key
        )

    def link_report(self) -> bytes:
        """Return the authenticated link report of what the downlink delivered so far."""
        meter = self.downlink
        frame = LinkReportFrame(
            self.agent_id,
            self._sequence.take(),
            self._clock_ns(),
            meter.received,
            meter.expected,
            meter.last_sequence,
            meter.round_trip_ns,
            meter.downlink_ns,
        )
        return encode(frame, self._key)

    def receive(
        self, datagram: bytes, now: float
    ) -> tuple[AppliedCommand | None, Transition | None]:
        """Handle one datagram that arrived at sim time ``now``.

        Returns the command if the agent took it over, and the failsafe transition that
        caused (back to NOMINAL). A verified command that answers odometry of this session,
        is newer than the one being flown and of no older generation is taken over; it counts
        as valid for the failsafe only if it answers odometry at most ``max_command_age`` old
        (on this agent's own clock, no sync needed). A stale one is flown all the same in
        normal flight (it answers newer odometry than the one it replaces) but puts off no
        failsafe, so answers to a dead uplink still end in a hold after ``holdAfter``. A
        failsafe frame replaces the failsafe settings.
        The downlink meter counts every verified command of this session, flown or not,
        since each one crossed the link.
        """
        frame = self.receiver.verify(datagram)
        if isinstance(frame, FailsafeFrame):
            self.receiver.commit(frame)
            self._take_failsafe(frame)
            return None, None
        if not isinstance(frame, CommandFrame) or not self._of_this_session(frame):
            return None, None
        self.receiver.commit(frame)
        arrival_ns = self._clock_ns()
        round_trip = (arrival_ns - frame.odom_sent_ns) - (frame.sent_ns - frame.odom_received_ns)
        self.downlink.on_command(frame.sequence, round_trip, arrival_ns - frame.sent_ns)
        if not self._fresh(frame):
            return None, None
        self.command = frame
        applied = AppliedCommand(
            now, frame, round_trip * 1e-9, (arrival_ns - frame.odom_sent_ns) * 1e-9
        )
        if self._answer_age(frame, now, arrival_ns) > self.failsafe.spec.max_command_age:
            # Flown (it answers newer odometry than the command it replaces), but not valid:
            # the failsafe clock runs on, so a dead uplink still holds after holdAfter.
            self.stats.stale_answer += 1
            return applied, None
        return applied, self.failsafe.on_valid_command(now)

    def _answer_age(self, frame: CommandFrame, now: float, arrival_ns: int) -> float:
        """Seconds from the odometry a command answers to the command's arrival: on the
        failsafe clock when this agent noted when it sent that odometry (a simulation whose
        clock waits for the cloud must not age answers by wall time), else on its own wall
        clock (``odom_sent_ns`` is this agent's stamp: no sync needed)."""
        sent = self._sent_at.get(frame.odom_sequence)
        if sent is not None:
            return now - sent
        return (arrival_ns - frame.odom_sent_ns) * 1e-9

    def _take_failsafe(self, frame: FailsafeFrame) -> None:
        """Fly from now on with the fleet's failsafe settings the proxy sent (verified,
        within the spec's bounds); the timers keep running, only the limits change."""
        spec = FailsafeSpec(
            hold_after=frame.hold_after,
            land_after=frame.land_after,
            descent_rate=frame.descent_rate,
            max_command_age=frame.max_command_age,
        )
        if spec != self.failsafe.spec:
            self.failsafe.spec = spec
            self.failsafe_updates += 1

    def _of_this_session(self, frame: CommandFrame) -> bool:
        if self._session_start <= frame.odom_sequence < self._sequence.next_value:
            return True
        self.stats.stale_echo += 1
        return False

    def _fresh(self, frame: CommandFrame) -> bool:
        current = self.command
        if current is None:
            return True
        if frame.generation < current.generation:
            self.stats.stale_generation += 1
            return False
        if frame.generation == current.generation and frame.sequence < current.sequence:
            self.stats.superseded += 1
            return False
        return True

    def update(self, now: float, position: Vector3) -> list[Transition]:
        """Advance the failsafe timers to sim time ``now``."""
        return self.failsafe.update(now, position)

    @property
    def mode(self) -> Mode:
        """Return who flies the agent now."""
        return self.failsafe.mode

    def cloud_setpoint(self) -> AttitudeCommand | None:
        """Return the cloud's command as flown in NOMINAL (clamped to the input bounds)."""
        frame = self.command
        if frame is None:
            return None
        return AttitudeCommand(frame.roll, frame.pitch, frame.yaw_rate, frame.thrust).clamped(
            self.config.bounds
        )

    def setpoint(self, position: Vector3, velocity: Vector3, yaw: float) -> AttitudeCommand | None:
        """Return the attitude-thrust command to fly now, or None when the motors are off."""
        mode = self.failsafe.mode
        if mode is Mode.DISARMED:
            return None
        if mode is Mode.NOMINAL:
            return self.cloud_setpoint()
        hold = self.failsafe.hold_point or position
        if mode is Mode.LAND:
            target: Vector3 = (hold[0], hold[1], position[2])
            target_velocity: Vector3 = (0.0, 0.0, -self.failsafe.spec.descent_rate)
        else:
            target, target_velocity = hold, (0.0, 0.0, 0.0)
        return track(
            position,
            velocity,
            yaw,
            target,
            target_velocity,
            gains=self.config.gains,
            bounds=self.config.bounds,
            model=self.config.model,
        )


def yaw_of(orientation: Quaternion) -> float:
    """Return the ZYX yaw [rad] of a (w, x, y, z) quaternion."""
    w, x, y, z = orientation
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))

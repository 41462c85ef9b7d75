"""The proxy's pure core: datagrams and ROS messages in, ROS messages and datagrams out.

No sockets, no DDS, no clocks: the shell (`udp_proxy.proxy`) passes receive times and
addresses in, publishes what `on_datagram` returns and sends what `on_command` returns.
Not thread-safe; the shell serialises calls.

A command is checked completely (values, agent, return address, the odometry it answers)
before the router sees it, because routing commits: the first valid command of a new owner
switches the agent over, and it must be a command that is actually sent.

Hot standby (``spec.replicas > 1``): the instances of one controller sign their commands as
``<controller>#<instance>`` and are routed as the controller. Of the active pair, one
instance drives each agent: the one that commanded first, until it has been silent for
``instance_failover``; then the newest command of another instance (kept while it did not
drive) is sent at once by `fail_over`, and that instance drives from then on.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from enum import StrEnum

from cnmpc_fleet.command_auth import verified
from cnmpc_fleet.contracts import split_instance
from cnmpc_fleet.ros.fleet_msgs import Assignment, AttitudeThrustCommand, LinkState
from cnmpc_fleet.ros.msgs import Odometry
from cnmpc_fleet.spec.model import FailsafeSpec
from udp_proxy.link_state import (
    Address,
    AgentLink,
    Driver,
    LinkEstimate,
    LinkWindows,
    OdometryRecord,
    StandbyCommand,
)
from udp_proxy.routing import AssignmentStats, CommandDrop, Pair, Router
from udp_proxy.translate import (
    command_frame,
    command_within,
    finite,
    link_state_message,
    odometry_message,
    wire_controller_id,
)
from udp_proxy.wire import (
    DEFAULT_WINDOW,
    CommandFrame,
    FailsafeFrame,
    FrameType,
    HelloFrame,
    HelloState,
    OdometryFrame,
    Receiver,
    ReplayWindow,
    encode,
)
from udp_proxy.wire.frames import frame_type

UPLINK_TYPES = frozenset({FrameType.ODOMETRY, FrameType.HELLO, FrameType.LINK_REPORT})


class UplinkDrop(StrEnum):
    """Why the proxy dropped an uplink frame (the codec's reasons aside)."""

    RATE_LIMITED = "rate_limited"
    """Over ``source_rate`` datagrams per second from one address, before any check: a storm
    from one source costs the proxy a dictionary lookup per datagram, not an HMAC."""

    AGENT_OUT_OF_RANGE = "agent_out_of_range"
    """Agent id 0 or above ``max_agent_id``: each agent costs ROS endpoints, so the proxy
    takes only the ids a fleet can have."""


FAILSAFE_PERIOD_NS = 1_000_000_000
"""The proxy re-sends each agent the fleet's failsafe settings this often (and on a join)."""


@dataclass(frozen=True)
class CoreConfig:
    """What the core needs from the proxy's settings."""

    fleet: str | None = None
    max_agent_id: int = 100_000
    windows: LinkWindows = field(default_factory=LinkWindows)
    replay_window: int = DEFAULT_WINDOW
    failsafe: FailsafeSpec | None = None
    """The Fleet's ``spec.failsafe``, sent to every agent; None: agents keep their own."""
    source_rate: float = 500.0
    """Datagrams per second one source address may send (an agent sends about 56: odometry
    at 50 Hz, link reports at 5 Hz); above it the excess is dropped before the HMAC."""
    source_burst: float = 100.0
    """Datagrams one source may send at once above that rate."""
    command_key: bytes | None = field(default=None, repr=False)
    """The fleet's command key: a command is forwarded only if its tag verifies under it
    and its sequence is new for its (controller, generation); None: not checked."""
    instance_failover: float = 0.15
    """Seconds without a command from the instance driving an agent after which another
    instance of the same controller takes over (1.5 control periods at the default
    ``nmpc.samplingTime``)."""


@dataclass(frozen=True)
class Heard:
    """What one accepted uplink frame asks of the shell."""

    agent_id: int
    odometry: Odometry | None
    """Publish this on ``/uav<i>/odometry``."""
    reply: tuple[Address, bytes] | None = None
    """Send this datagram (the fleet's failsafe settings) to this address."""


@dataclass(frozen=True)
class Outgoing:
    """A command frame to send."""

    agent_id: int
    address: Address
    datagram: bytes
    pair: Pair


@dataclass
class CoreStats:
    """Counters of everything the core decided."""

    datagrams: int = 0
    accepted: Counter[str] = field(default_factory=Counter)
    """authenticated uplink frames by type"""
    uplink_drops: Counter[str] = field(default_factory=Counter)
    forwarded: Counter[str] = field(default_factory=Counter)
    """commands sent, by controller"""
    dropped: Counter[str] = field(default_factory=Counter)
    """commands not sent, by `CommandDrop`"""
    failsafe_sent: int = 0
    """failsafe frames sent to agents"""
    instance_failovers: int = 0
    """times a standby instance took an agent over from a silent one"""


@dataclass(frozen=True)
class Snapshot:
    """A consistent copy of the core's state for metrics and tests."""

    stats: CoreStats
    codec_drops: dict[str, int]
    assignment_generation: int | None
    assignments: AssignmentStats
    links: list[LinkEstimate]
    active: dict[int, Pair]
    drivers: dict[int, str] = field(default_factory=dict)
    """agent -> instance driving it (hot standby; "" for a controller that runs alone)"""


class TokenBucket:
    """One token bucket: ``rate`` per second, up to ``burst`` at once."""

    def __init__(self, rate: float, burst: float) -> None:
        self.rate, self.burst = rate, burst
        self._tokens, self._last = burst, 0

    def available(self, now_ns: int) -> bool:
        """Refill to ``now_ns``; return whether a token is there (none is spent)."""
        elapsed = max(0, now_ns - self._last) if self._last else 0
        self._tokens = min(self.burst, self._tokens + elapsed * 1e-9 * self.rate)
        self._last = now_ns
        return self._tokens >= 1.0

    def take(self, now_ns: int) -> bool:
        """Spend one token; False when there is none."""
        if not self.available(now_ns):
            return False
        self._tokens -= 1.0
        return True


class SourceLimiter:
    """A token bucket per source address, so one flooding source cannot starve the rest.

    Bounded: beyond ``max_sources`` tracked addresses the full (idle) buckets are forgotten,
    and if all are busy the table starts afresh (a storm from many spoofed sources gets
    through this, as it would any per-source limit, and costs one HMAC each).
    """

    def __init__(self, rate: float, burst: float, max_sources: int = 4096) -> None:
        self.rate, self.burst, self.max_sources = rate, burst, max_sources
        self._buckets: dict[Address, tuple[float, int]] = {}

    def take(self, source: Address, now_ns: int) -> bool:
        """Spend one token of ``source``; False when it has none left."""
        tokens, last = self._buckets.get(source, (self.burst, now_ns))
        tokens = min(self.burst, tokens + max(0, now_ns - last) * 1e-9 * self.rate)
        if tokens < 1.0:
            self._buckets[source] = (tokens, now_ns)
            return False
        if source not in self._buckets and len(self._buckets) >= self.max_sources:
            self._forget_idle(now_ns)
        self._buckets[source] = (tokens - 1.0, now_ns)
        return True

    def _forget_idle(self, now_ns: int) -> None:
        refill_ns = self.burst / self.rate * 1e9
        self._buckets = {
            source: bucket
            for source, bucket in self._buckets.items()
            if now_ns - bucket[1] < refill_ns
        }
        if len(self._buckets) >= self.max_sources:
            self._buckets.clear()


class ProxyCore:
    """Per-agent link state, routing and translation for one proxy."""

    def __init__(self, key: bytes, config: CoreConfig | None = None):
        self.config = config or CoreConfig()
        self.receiver = Receiver(
            key, expect=UPLINK_TYPES, window=ReplayWindow(self.config.replay_window)
        )
        self.router = Router(self.config.fleet)
        self.links: dict[int, AgentLink] = {}
        self.stats = CoreStats()
        self._key = key
        self._sources = SourceLimiter(self.config.source_rate, self.config.source_burst)
        self._failover_ns = int(self.config.instance_failover * 1e9)

    def on_datagram(self, data: bytes, address: Address, now_ns: int) -> Heard | None:
        """Handle one datagram received at ``now_ns`` from ``address``; never raises on data.

        The frame's sequence is committed to the replay window only after every check, the
        core's own included: a dropped frame changes no state (issue 13, F1).
        """
        self.stats.datagrams += 1
        if not self._sources.take(address, now_ns):
            self.stats.uplink_drops[UplinkDrop.RATE_LIMITED] += 1
            return None
        frame = self.receiver.verify(data)
        if frame is None:
            return None
        if not 1 <= frame.agent_id <= self.config.max_agent_id:
            self.stats.uplink_drops[UplinkDrop.AGENT_OUT_OF_RANGE] += 1
            return None
        if isinstance(frame, CommandFrame | FailsafeFrame):  # excluded by the receiver
            return None
        self.receiver.commit(frame)
        link = self.links.get(frame.agent_id)
        if link is None:
            link = self.links[frame.agent_id] = AgentLink(
                frame.agent_id, now_ns, self.config.windows
            )
        link.on_frame(frame, address, now_ns)
        self.stats.accepted[frame_type(frame).name.lower()] += 1
        odometry = odometry_message(frame) if isinstance(frame, OdometryFrame) else None
        joined = isinstance(frame, HelloFrame) and frame.state is HelloState.JOIN
        return Heard(frame.agent_id, odometry, self._failsafe_reply(link, now_ns, joined))

    def _failsafe_reply(
        self, link: AgentLink, now_ns: int, joined: bool
    ) -> tuple[Address, bytes] | None:
        """The fleet's failsafe settings for an agent that joined or was not told for a
        while; a lost one is re-sent a period later."""
        spec = self.config.failsafe
        if spec is None or link.address is None:
            return None
        last = link.failsafe_sent_ns
        if not joined and last is not None and now_ns - last < FAILSAFE_PERIOD_NS:
            return None
        link.failsafe_sent_ns = now_ns
        frame = FailsafeFrame(
            link.agent_id,
            link.failsafe_sequence.take(),
            now_ns,
            spec.hold_after,
            spec.land_after,
            spec.descent_rate,
            spec.max_command_age,
        )
        self.stats.failsafe_sent += 1
        return link.address, encode(frame, self._key)

    def on_command(
        self, agent_id: int, msg: AttitudeThrustCommand, now_ns: int
    ) -> Outgoing | CommandDrop:
        """Route one command received on ``/uav<agent_id>/command``; return what to send."""
        checked = self._check(agent_id, msg)
        if isinstance(checked, CommandDrop):
            self.stats.dropped[checked] += 1
            return checked
        link, odometry = checked
        controller, instance = split_instance(msg.controller_id)
        routed = self.router.route(agent_id, controller, msg.generation)
        if isinstance(routed, CommandDrop):
            self.stats.dropped[routed] += 1
            return routed
        link.command_sequences[(msg.controller_id, msg.generation)] = msg.sequence
        driver = link.driver
        other = (
            driver is not None
            and Pair(driver.controller, driver.generation) == routed
            and driver.instance != instance
        )
        if other and driver is not None and now_ns - driver.last_ns <= self._failover_ns:
            link.standby = StandbyCommand(instance, msg, odometry, now_ns)
            self.stats.dropped[CommandDrop.STANDBY_INSTANCE] += 1
            return CommandDrop.STANDBY_INSTANCE
        if other:
            self.stats.instance_failovers += 1
        return self._send_command(link, msg, odometry, routed, instance, now_ns)

    def _send_command(
        self,
        link: AgentLink,
        msg: AttitudeThrustCommand,
        odometry: OdometryRecord,
        routed: Pair,
        instance: str,
        now_ns: int,
    ) -> Outgoing:
        assert link.address is not None
        link.driver = Driver(routed.controller, routed.generation, instance, now_ns)
        if link.standby is not None and link.standby.instance == instance:
            link.standby = None
        frame = command_frame(msg, link.agent_id, link.commands.take(), now_ns, odometry)
        link.packets_down += 1
        self.stats.forwarded[routed.controller] += 1
        return Outgoing(link.agent_id, link.address, encode(frame, self._key), routed)

    def fail_over(self, now_ns: int) -> list[Outgoing]:
        """Send the standby command of every agent whose driving instance has been silent
        for ``instance_failover``, if that command is itself that recent; its instance
        drives the agent from now on. Call every few milliseconds."""
        sent = []
        for link in self.links.values():
            driver, standby = link.driver, link.standby
            if driver is None or standby is None or link.address is None:
                continue
            if now_ns - driver.last_ns <= self._failover_ns:
                continue
            link.standby = None
            if now_ns - standby.received_ns > self._failover_ns:
                continue
            if self.router.active.get(link.agent_id) != Pair(driver.controller, driver.generation):
                continue
            self.stats.instance_failovers += 1
            pair = Pair(driver.controller, driver.generation)
            sent.append(
                self._send_command(
                    link, standby.msg, standby.odometry, pair, standby.instance, now_ns
                )
            )
        return sent

    def _check(
        self, agent_id: int, msg: AttitudeThrustCommand
    ) -> tuple[AgentLink, OdometryRecord] | CommandDrop:
        if not finite(msg):
            return CommandDrop.NON_FINITE
        if not command_within(msg):
            return CommandDrop.OUT_OF_BOUNDS
        if not wire_controller_id(split_instance(msg.controller_id)[0]):
            return CommandDrop.MALFORMED
        if msg.agent_id != agent_id:
            return CommandDrop.WRONG_AGENT
        key = self.config.command_key
        if key is not None and not verified(key, msg):
            return CommandDrop.BAD_SIGNATURE
        link = self.links.get(agent_id)
        if link is None or link.address is None:
            return CommandDrop.UNKNOWN_AGENT
        pair = (msg.controller_id, msg.generation)
        if key is not None and msg.sequence <= link.command_sequences.get(pair, -1):
            return CommandDrop.REPLAYED
        odometry = link.odometry.find(msg.odometry_stamp.to_ns())
        if odometry is None:
            return CommandDrop.UNKNOWN_ODOMETRY
        return link, odometry

    def on_assignment(self, msg: Assignment) -> bool:
        """Take a new assignment (see `Router.on_assignment`)."""
        return self.router.on_assignment(msg)

    def agent_ids(self) -> list[int]:
        """Return the agents heard from, in order."""
        return sorted(self.links)

    def link_state(self, agent_id: int, now_ns: int) -> LinkState | None:
        """Return an agent's LinkState, or None unless the proxy can reach it now."""
        link = self.links.get(agent_id)
        if link is None or link.address is None:
            return None
        return link_state_message(link.estimate(), now_ns)

    def snapshot(self) -> Snapshot:
        """Return a copy of the counters and estimates."""
        stats = CoreStats(
            self.stats.datagrams,
            Counter(self.stats.accepted),
            Counter(self.stats.uplink_drops),
            Counter(self.stats.forwarded),
            Counter(self.stats.dropped),
            self.stats.failsafe_sent,
            self.stats.instance_failovers,
        )
        router = self.router
        return Snapshot(
            stats=stats,
            codec_drops=self.receiver.counters.as_dict(),
            assignment_generation=router.generation,
            assignments=AssignmentStats(**vars(router.stats)),
            links=[link.estimate() for link in self.links.values()],
            active=dict(router.active),
            drivers={
                agent: link.driver.instance
                for agent, link in self.links.items()
                if link.driver is not None
            },
        )

"""What the proxy knows about each agent's link: where it is, and how well the link works.

Pure: frames and receive times in, estimates out; the shell owns sockets and clocks.

* The return address is learned only from authenticated odometry and hello frames, and only
  from one newer than every frame the agent sent before (as WireGuard roams its endpoints):
  a forged frame fails the tag, a replayed one the replay window, and a captured frame that
  is delivered late cannot pull the commands back to an older source either.
* Uplink delay is receive time minus the agent's ``sent_ns``: it assumes the agent's clock is
  synchronised with the proxy's (NTP or PTP in the field; one clock on one host in tests).
* Uplink loss comes from gaps in the agent's sequence numbers. An agent numbers every frame
  it sends from one counter (odometry, hello, link reports alike), so the gaps are the
  frames of any type lost on the way, over a sliding window of recent sequences.
* The downlink (which commands arrived, their delay, the round trip) only the agent sees; it
  reports that in link-report frames (udp_proxy/wire/README.md), which this module turns
  into a downlink loss over a sliding window of reports and median delays.

During a silence nothing changes: the estimates describe the link as it was last heard,
and the caller reports how long ago that was (``last_seen_ns``).
"""

from __future__ import annotations

import math
import statistics
from collections import deque
from dataclasses import dataclass, field

from cnmpc_fleet.ros.fleet_msgs import AttitudeThrustCommand
from udp_proxy.wire import (
    HelloFrame,
    HelloState,
    LinkReportFrame,
    OdometryFrame,
    SequenceCounter,
    initial_sequence,
)

Address = tuple[str, int]
UplinkFrame = OdometryFrame | HelloFrame | LinkReportFrame

NS = 1e-9


@dataclass
class SequenceLoss:
    """Fraction of the last ``size`` sequence numbers that never arrived.

    Keeps a bitmap below the highest sequence seen, like the replay window: a reordered
    frame fills its gap when it arrives. Duplicates never get here (the codec drops them).
    """

    size: int = 250
    highest: int | None = None
    span: int = 0
    seen: int = 0  # bit k set: sequence (highest - k) arrived

    def add(self, sequence: int) -> None:
        """Record that ``sequence`` arrived."""
        if self.highest is None:
            self.highest, self.span, self.seen = sequence, 1, 1
            return
        if sequence > self.highest:
            shift = sequence - self.highest
            self.seen = 1 if shift >= self.size else ((self.seen << shift) | 1)
            self.seen &= (1 << self.size) - 1
            self.span = min(self.size, self.span + shift)
            self.highest = sequence
            return
        offset = self.highest - sequence
        if offset < self.span:
            self.seen |= 1 << offset

    def loss(self) -> float:
        """Return the lost fraction of the window, NaN before the first frame."""
        if self.span == 0:
            return math.nan
        return 1.0 - self.seen.bit_count() / self.span


@dataclass
class RecentSamples:
    """The last ``size`` measurements of one delay [ns], summarised by their median.

    The median, not the mean: on a shared machine a few frames wait behind a descheduled
    thread, and one such outlier should not move the delay a predictor compensates.
    """

    size: int = 50
    values: deque[int] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.values = deque(maxlen=self.size)

    def add(self, value: int) -> None:
        """Keep one measurement, forgetting the oldest beyond ``size``."""
        self.values.append(value)

    def median_s(self) -> float:
        """Return the median in seconds, NaN before the first measurement."""
        if not self.values:
            return math.nan
        return float(statistics.median(self.values)) * NS

    def clear(self) -> None:
        """Forget every measurement."""
        self.values.clear()


@dataclass
class DownlinkReports:
    """The downlink as the agent's link reports describe it.

    Counts in a report are cumulative since the agent joined, so the loss over the window is
    the difference between the newest and the oldest report kept; a lost report loses
    nothing. A report older than the newest one used (UDP reordering) is ignored.
    """

    size: int = 25
    counts: deque[tuple[int, int]] = field(init=False, repr=False)
    round_trip: RecentSamples = field(default_factory=lambda: RecentSamples(10))
    downlink: RecentSamples = field(default_factory=lambda: RecentSamples(10))
    newest_sequence: int | None = None
    command_sequence: int = 0

    def __post_init__(self) -> None:
        self.counts = deque(maxlen=self.size)

    def add(self, report: LinkReportFrame) -> None:
        """Use one authenticated report."""
        if self.newest_sequence is not None and report.sequence <= self.newest_sequence:
            return
        self.newest_sequence = report.sequence
        if self.counts and report.commands_expected < self.counts[-1][1]:
            self.reset()
            self.newest_sequence = report.sequence
        self.counts.append((report.commands_received, report.commands_expected))
        if report.commands_received and report.command_sequence != self.command_sequence:
            self.command_sequence = report.command_sequence
            self.round_trip.add(report.round_trip_ns)
            self.downlink.add(report.downlink_ns)

    def loss(self) -> float:
        """Return the lost fraction of commands over the window, NaN before any command."""
        if not self.counts:
            return math.nan
        received, expected = self.counts[-1]
        if len(self.counts) > 1 and expected > self.counts[0][1]:
            received -= self.counts[0][0]
            expected -= self.counts[0][1]
        if expected <= 0:
            return math.nan
        return min(1.0, max(0.0, 1.0 - received / expected))

    def reset(self) -> None:
        """Forget everything (the agent rejoined and counts from zero again)."""
        self.counts.clear()
        self.round_trip.clear()
        self.downlink.clear()
        self.newest_sequence = None
        self.command_sequence = 0


@dataclass(frozen=True)
class OdometryRecord:
    """The stamps of one odometry frame, for the command frames that answer it."""

    sequence: int
    sent_ns: int
    received_ns: int


@dataclass
class OdometryRing:
    """The last ``size`` odometry frames of one agent, found by their ROS stamp.

    The proxy publishes odometry with ``header.stamp`` = the frame's ``sent_ns``, and a
    command names the odometry it was computed from by that stamp; the command frame must
    echo that frame's sequence and times (udp_proxy/wire/README.md).
    """

    size: int = 64
    records: dict[int, OdometryRecord] = field(default_factory=dict)

    def add(self, frame: OdometryFrame, received_ns: int) -> None:
        """Remember one odometry frame, forgetting the oldest beyond ``size``."""
        self.records.pop(frame.sent_ns, None)
        self.records[frame.sent_ns] = OdometryRecord(frame.sequence, frame.sent_ns, received_ns)
        while len(self.records) > self.size:
            del self.records[next(iter(self.records))]

    def find(self, stamp_ns: int) -> OdometryRecord | None:
        """Return the odometry stamped ``stamp_ns``, or None when unknown or forgotten."""
        return self.records.get(stamp_ns)

    def clear(self) -> None:
        """Forget every frame (the agent left or rejoined: it would refuse their echoes)."""
        self.records.clear()


@dataclass(frozen=True)
class LinkWindows:
    """Sizes of the sliding windows behind the estimates."""

    loss: int = 250
    """uplink sequences (5 s of odometry at 50 Hz plus link reports)"""
    delay: int = 50
    """uplink delay samples (1 s of odometry at 50 Hz)"""
    reports: int = 25
    """link reports (5 s at 5 Hz)"""
    odometry: int = 64
    """odometry frames a command may answer (1.3 s at 50 Hz)"""


@dataclass(frozen=True)
class LinkEstimate:
    """One agent's link as last measured: delays [s] (NaN until measured), loss fractions."""

    agent_id: int
    address: Address | None
    last_seen_ns: int
    uplink_delay: float
    downlink_delay: float
    round_trip: float
    loss_up: float
    loss_down: float
    packets_up: int
    packets_down: int


@dataclass
class Driver:
    """The instance of the active (controller, generation) that drives one agent."""

    controller: str
    generation: int
    instance: str
    last_ns: int
    """When its last command was sent (proxy clock)."""


@dataclass(frozen=True)
class StandbyCommand:
    """A checked command of a standby instance, kept to be sent if the driver falls silent."""

    instance: str
    msg: AttitudeThrustCommand
    odometry: OdometryRecord
    received_ns: int


class AgentLink:
    """Everything the proxy tracks about one agent's link."""

    def __init__(self, agent_id: int, now_ns: int, windows: LinkWindows | None = None):
        self.agent_id = agent_id
        self.windows = windows or LinkWindows()
        self.address: Address | None = None
        self.last_seen_ns = now_ns
        self.packets_up = 0
        self.packets_down = 0
        self.highest_sequence: int | None = None
        self.uplink_loss = SequenceLoss(self.windows.loss)
        self.uplink_delay = RecentSamples(self.windows.delay)
        self.reports = DownlinkReports(self.windows.reports)
        self.odometry = OdometryRing(self.windows.odometry)
        self.commands = SequenceCounter(initial_sequence(now_ns))
        """The proxy's numbering of its commands to this agent: consecutive, so the agent
        can count the gaps (lost commands) it reports."""
        self.failsafe_sequence = SequenceCounter(initial_sequence(now_ns))
        """Numbering of the failsafe frames to this agent (its own replay window there)."""
        self.failsafe_sent_ns: int | None = None
        self.command_sequences: dict[tuple[str, int], int] = {}
        """Highest command sequence forwarded per (controller, generation): with command
        authentication a captured command cannot be replayed on DDS."""
        self.driver: Driver | None = None
        """The controller instance whose commands reach the agent (hot standby)."""
        self.standby: StandbyCommand | None = None
        """The newest valid command of another instance of the driving pair, not sent."""

    def on_frame(self, frame: UplinkFrame, address: Address, received_ns: int) -> None:
        """Account for one authenticated uplink frame from ``address``."""
        newest = self.highest_sequence is None or frame.sequence > self.highest_sequence
        if newest:
            self.highest_sequence = frame.sequence
            if isinstance(frame, HelloFrame) and frame.state is HelloState.JOIN:
                self._new_session()
        self.packets_up += 1
        self.last_seen_ns = received_ns
        self.uplink_loss.add(frame.sequence)
        if isinstance(frame, OdometryFrame):
            self.uplink_delay.add(received_ns - frame.sent_ns)
            self.odometry.add(frame, received_ns)
        elif isinstance(frame, LinkReportFrame):
            self.reports.add(frame)
            return
        if not newest:
            return
        if isinstance(frame, HelloFrame) and frame.state is HelloState.LEAVE:
            self.address = None
            self.odometry.clear()
        else:
            self.address = address

    def _new_session(self) -> None:
        """Start the windows afresh: a (re)joined agent numbers from its clock again."""
        self.failsafe_sent_ns = None
        self.uplink_loss = SequenceLoss(self.windows.loss)
        self.uplink_delay.clear()
        self.reports.reset()
        self.odometry.clear()

    def estimate(self) -> LinkEstimate:
        """Return the current estimates."""
        return LinkEstimate(
            agent_id=self.agent_id,
            address=self.address,
            last_seen_ns=self.last_seen_ns,
            uplink_delay=self.uplink_delay.median_s(),
            downlink_delay=self.reports.downlink.median_s(),
            round_trip=self.reports.round_trip.median_s(),
            loss_up=self.uplink_loss.loss(),
            loss_down=self.reports.loss(),
            packets_up=self.packets_up,
            packets_down=self.packets_down,
        )

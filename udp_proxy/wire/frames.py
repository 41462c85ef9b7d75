"""The frames of the agent <-> proxy UDP tunnel (paper Sec. II-C) and their byte layout.

Each frame is a fixed-size little-endian record: a 24-byte header, a payload whose size the
frame type fixes, and a 16-byte truncated HMAC-SHA256 tag over everything before it. Fixed
sizes let a receiver reject a frame by its length before doing any cryptography, and keep the
layout a table one can check by hand (README.md beside this file).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from enum import IntEnum

MAGIC = b"CF"
"""First two bytes of every frame ("Cloud Fleet"); filters stray traffic before the HMAC."""

VERSION = 1
"""Wire-format version; a receiver drops any other value (no silent reinterpretation)."""

TAG_SIZE = 16
"""Bytes of HMAC-SHA256 kept: 128 bits, the truncation RFC 2104 and RFC 4868 allow."""

MIN_KEY_BYTES = 32
"""Shortest accepted link key: 256 bits, the HMAC-SHA256 block's natural key size (RFC 2104
asks for at least the output length)."""

CONTROLLER_ID_SIZE = 32
"""Fixed width of the controller id field: UTF-8, NUL-padded."""

HEADER = struct.Struct("<2sBBIQq")
"""magic, version, frame type, agent id, sequence, send time [ns, sender's clock]."""

ODOMETRY = struct.Struct("<13d")
"""position (3) [m, world ENU], velocity (3) [m/s, world], orientation (w, x, y, z) (4),
angular velocity (3) [rad/s, body FLU]."""

COMMAND = struct.Struct(f"<4dQqqQ{CONTROLLER_ID_SIZE}s")
"""roll [rad], pitch [rad], yaw rate [rad/s], mass-normalised thrust [m/s^2], odometry
sequence echoed, odometry send time echoed [ns, agent clock], odometry receive time [ns,
proxy clock], assignment generation, controller id."""

HELLO = struct.Struct("<B7s")
"""hello state, seven reserved bytes that must be zero."""

LINK_REPORT = struct.Struct("<QQQqq")
"""commands received, commands expected (both cumulative since the agent joined), sequence
of the command that arrived last, its round trip [ns, no clock sync needed] and its downlink
delay [ns, needs synced clocks]."""


FAILSAFE = struct.Struct("<4d")
"""hold after [s], land after [s], descent rate [m/s], max command age [s]: the Fleet's
``spec.failsafe``, sent down by the proxy so it reaches every agent."""


class FrameType(IntEnum):
    """The frame-type byte; it also fixes the direction (command and failsafe go down)."""

    ODOMETRY = 1
    COMMAND = 2
    HELLO = 3
    LINK_REPORT = 4
    FAILSAFE = 5


class HelloState(IntEnum):
    """What a hello frame announces: an agent coming online or leaving on purpose."""

    JOIN = 1
    LEAVE = 2


PAYLOADS: dict[FrameType, struct.Struct] = {
    FrameType.ODOMETRY: ODOMETRY,
    FrameType.COMMAND: COMMAND,
    FrameType.HELLO: HELLO,
    FrameType.LINK_REPORT: LINK_REPORT,
    FrameType.FAILSAFE: FAILSAFE,
}

FRAME_SIZES: dict[FrameType, int] = {
    kind: HEADER.size + payload.size + TAG_SIZE for kind, payload in PAYLOADS.items()
}
"""Total length of each frame type in bytes (144, 136, 48, 80 and 72)."""

Vector3 = tuple[float, float, float]
Quaternion = tuple[float, float, float, float]


@dataclass(frozen=True)
class OdometryFrame:
    """One agent's state, sent up to the proxy (the paper's x_i(k) = [p, p_dot, q])."""

    agent_id: int
    sequence: int
    sent_ns: int
    position: Vector3
    velocity: Vector3
    orientation: Quaternion
    angular_velocity: Vector3


@dataclass(frozen=True)
class CommandFrame:
    """One attitude-thrust command sent down to an agent (the paper's u_i(k - d2)).

    The echoed odometry stamps let the agent measure the delay its controller compensates:
    uplink = odom_received_ns - odom_sent_ns, downlink = arrival - sent_ns (both need synced
    clocks), and round trip = arrival - odom_sent_ns - (sent_ns - odom_received_ns), which
    needs none because each difference is taken on one clock.
    """

    agent_id: int
    sequence: int
    sent_ns: int
    roll: float
    pitch: float
    yaw_rate: float
    thrust: float
    odom_sequence: int
    odom_sent_ns: int
    odom_received_ns: int
    generation: int
    controller_id: str


@dataclass(frozen=True)
class HelloFrame:
    """An agent's announcement that it joined or is leaving, so the proxy need not time out."""

    agent_id: int
    sequence: int
    sent_ns: int
    state: HelloState


@dataclass(frozen=True)
class LinkReportFrame:
    """What an agent measured of the downlink, sent up a few times a second.

    The proxy sees the uplink by itself (odometry arrival times and sequence gaps) but not
    the downlink: only the agent knows which commands arrived and when. Counts are cumulative
    since the agent joined, so a lost report loses nothing: the proxy differences any two
    reports. ``commands_expected`` spans the command sequences the agent saw (the proxy
    numbers its commands to each agent consecutively), so expected - received were lost.
    The delays are those of the command that arrived last (``command_sequence``), zero
    while ``commands_received`` is zero.
    """

    agent_id: int
    sequence: int
    sent_ns: int
    commands_received: int
    commands_expected: int
    command_sequence: int
    round_trip_ns: int
    downlink_ns: int


@dataclass(frozen=True)
class FailsafeFrame:
    """The fleet's onboard failsafe settings (``spec.failsafe``), sent by the proxy to each
    agent when it joins and once a second, so the Fleet's section reaches the robots."""

    agent_id: int
    sequence: int
    sent_ns: int
    hold_after: float
    land_after: float
    descent_rate: float
    max_command_age: float


Frame = OdometryFrame | CommandFrame | HelloFrame | LinkReportFrame | FailsafeFrame

FRAME_TYPES: dict[type[Frame], FrameType] = {
    OdometryFrame: FrameType.ODOMETRY,
    CommandFrame: FrameType.COMMAND,
    HelloFrame: FrameType.HELLO,
    LinkReportFrame: FrameType.LINK_REPORT,
    FailsafeFrame: FrameType.FAILSAFE,
}


def frame_type(frame: Frame) -> FrameType:
    """Return the wire type of a frame object."""
    return FRAME_TYPES[type(frame)]

"""Sample frames and helpers shared by the wire tests."""

from __future__ import annotations

import struct

from udp_proxy.wire import (
    CommandFrame,
    FailsafeFrame,
    HelloFrame,
    HelloState,
    LinkReportFrame,
    OdometryFrame,
    tag,
)
from udp_proxy.wire.frames import HEADER, MAGIC, VERSION

KEY = bytes(range(32))
OTHER_KEY = bytes(range(1, 33))

ODOMETRY = OdometryFrame(
    agent_id=7,
    sequence=1_000,
    sent_ns=1_700_000_000_123_456_789,
    position=(1.5, -2.25, 1.0),
    velocity=(0.1, 0.2, -0.3),
    orientation=(0.9987502603949663, 0.04997916927067833, 0.0, 0.0),
    angular_velocity=(0.01, -0.02, 0.5),
)
COMMAND = CommandFrame(
    agent_id=7,
    sequence=55,
    sent_ns=1_700_000_000_223_456_789,
    roll=0.1,
    pitch=-0.2,
    yaw_rate=0.05,
    thrust=9.81,
    odom_sequence=1_000,
    odom_sent_ns=1_700_000_000_123_456_789,
    odom_received_ns=1_700_000_000_173_456_789,
    generation=3,
    controller_id="cnmpc-2",
)
HELLO = HelloFrame(
    agent_id=7, sequence=999, sent_ns=1_700_000_000_000_000_000, state=HelloState.JOIN
)
LINK_REPORT = LinkReportFrame(
    agent_id=7,
    sequence=1_001,
    sent_ns=1_700_000_000_300_000_000,
    commands_received=480,
    commands_expected=500,
    command_sequence=55,
    round_trip_ns=41_000_000,
    downlink_ns=-3_000_000,
)
FAILSAFE = FailsafeFrame(
    agent_id=7,
    sequence=77,
    sent_ns=1_700_000_000_400_000_000,
    hold_after=0.5,
    land_after=3.0,
    descent_rate=0.5,
    max_command_age=0.3,
)
SAMPLES = (ODOMETRY, COMMAND, HELLO, LINK_REPORT, FAILSAFE)


def signed(
    kind: int,
    agent_id: int,
    sequence: int,
    payload: bytes,
    *,
    magic: bytes = MAGIC,
    version: int = VERSION,
    key: bytes = KEY,
) -> bytes:
    """Build a frame by hand with a valid tag, so one later check can be made to fail alone."""
    body = HEADER.pack(magic, version, kind, agent_id, sequence, 0) + payload
    return body + tag(key, body)


def odometry_payload(*values: float) -> bytes:
    """Pack 13 odometry floats (padding with zeros) without the encoder's finiteness check."""
    padded = (*values, *([0.0] * (13 - len(values))))
    return struct.pack("<13d", *padded)

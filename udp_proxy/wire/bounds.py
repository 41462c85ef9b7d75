"""The documented range of every numeric field on the wire (udp_proxy/wire/README.md).

A frame whose tag verifies can still carry values no real sender produces: a leaked key,
a buggy agent or a fuzzing insider. Everything downstream (replay window, link estimates,
the controllers' delay predictor, the agents' failsafe) assumes sane numbers, so the codec
drops a frame with any field outside these bounds as ``out_of_bounds`` before it touches any
state. The bounds are generous: a factor of ten or more beyond what a quadrotor fleet does.
"""

from __future__ import annotations

import dataclasses
import math

from cnmpc_fleet.spec.fields import field_info
from cnmpc_fleet.spec.model import FailsafeSpec
from udp_proxy.wire.frames import (
    CommandFrame,
    FailsafeFrame,
    Frame,
    HelloFrame,
    LinkReportFrame,
    OdometryFrame,
)

NS_PER_S = 1_000_000_000

MAX_AGENT_ID = 2**31 - 1
"""Agent ids are 1..2^31-1 (0 is no agent); the proxy narrows this to ``--max-agent-id``."""
MAX_SEQUENCE = 2**63 - 1
"""Sequences start at the sender's clock in microseconds (about 2^50 today); one above 2^63
could only come from a sender that wants to exhaust the counter space."""
MAX_STAMP_NS = 2**31 * NS_PER_S - 1
"""Send times are 0 .. 2^31 s after the epoch: what a ROS stamp (int32 seconds) can carry."""
MAX_GENERATION = 2**63 - 1

MAX_POSITION = 1.0e5
"""m, each coordinate"""
MAX_VELOCITY = 100.0
"""m/s, each component"""
QUATERNION_NORM = (0.9, 1.1)
"""an orientation is a unit quaternion; this leaves room for float32 estimators"""
MAX_ANGULAR_VELOCITY = 100.0
"""rad/s, each component"""

MAX_TILT = math.pi / 2
"""rad, |roll| and |pitch| of a command"""
MAX_YAW_RATE = 20.0
"""rad/s"""
MAX_THRUST = 100.0
"""m/s^2, mass-normalised; a command's thrust is 0..MAX_THRUST"""

MAX_COUNT = 2**48
"""commands received and expected of a link report (50 Hz for 178 000 years)"""
MAX_ROUND_TRIP_NS = 10 * NS_PER_S
"""a link report's round trip, 0..10 s: a link slower than that is down for the failsafe"""
MAX_DOWNLINK_NS = 60 * NS_PER_S
"""|downlink| of a link report, which needs synced clocks and may be negative by the offset"""


FAILSAFE_FIELDS = ("hold_after", "land_after", "descent_rate", "max_command_age")


def _spec_range(name: str) -> tuple[float, float]:
    info = field_info(next(f for f in dataclasses.fields(FailsafeSpec) if f.name == name))
    assert info.minimum is not None and info.maximum is not None
    return float(info.minimum), float(info.maximum)


FAILSAFE_RANGES = {name: _spec_range(name) for name in FAILSAFE_FIELDS}
"""A failsafe frame's fields: each within the Fleet spec's bounds of the same field
(`FailsafeSpec`), and hold_after below land_after, as the CRD demands."""


def within(frame: Frame) -> bool:
    """Return whether every numeric field of ``frame`` lies within its documented bounds."""
    if not (
        1 <= frame.agent_id <= MAX_AGENT_ID
        and frame.sequence <= MAX_SEQUENCE
        and 0 <= frame.sent_ns <= MAX_STAMP_NS
    ):
        return False
    if isinstance(frame, OdometryFrame):
        return _odometry_within(frame)
    if isinstance(frame, CommandFrame):
        return _command_within(frame)
    if isinstance(frame, LinkReportFrame):
        return _report_within(frame)
    if isinstance(frame, FailsafeFrame):
        return _failsafe_within(frame)
    return isinstance(frame, HelloFrame)


def _failsafe_within(frame: FailsafeFrame) -> bool:
    for name, (low, high) in FAILSAFE_RANGES.items():
        if not low <= getattr(frame, name) <= high:
            return False
    return frame.hold_after < frame.land_after


def _odometry_within(frame: OdometryFrame) -> bool:
    norm = math.sqrt(sum(c * c for c in frame.orientation))
    return (
        all(abs(c) <= MAX_POSITION for c in frame.position)
        and all(abs(c) <= MAX_VELOCITY for c in frame.velocity)
        and QUATERNION_NORM[0] <= norm <= QUATERNION_NORM[1]
        and all(abs(c) <= MAX_ANGULAR_VELOCITY for c in frame.angular_velocity)
    )


def _command_within(frame: CommandFrame) -> bool:
    return (
        abs(frame.roll) <= MAX_TILT
        and abs(frame.pitch) <= MAX_TILT
        and abs(frame.yaw_rate) <= MAX_YAW_RATE
        and 0.0 <= frame.thrust <= MAX_THRUST
        and frame.odom_sequence <= MAX_SEQUENCE
        and 0 <= frame.odom_sent_ns <= MAX_STAMP_NS
        and 0 <= frame.odom_received_ns <= MAX_STAMP_NS
        and frame.generation <= MAX_GENERATION
    )


def _report_within(frame: LinkReportFrame) -> bool:
    return (
        frame.commands_received <= MAX_COUNT
        and frame.commands_expected <= MAX_COUNT
        and frame.command_sequence <= MAX_SEQUENCE
        and 0 <= frame.round_trip_ns <= MAX_ROUND_TRIP_NS
        and abs(frame.downlink_ns) <= MAX_DOWNLINK_NS
    )

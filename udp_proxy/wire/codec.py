"""Encode and authenticate frames; decode and verify them without ever raising on input bytes.

Pure: no sockets, no clocks. The receiver checks cheap structure first (length, magic,
version, type), then the tag, then the field values, and only then the replay window.
`verify` changes no state at all; the receiver commits a frame's sequence to its window only
once the frame passed every check, its own included, so no dropped frame moves the window.
"""

from __future__ import annotations

import hmac
import math
import struct
from dataclasses import dataclass, field

from udp_proxy.wire.bounds import within
from udp_proxy.wire.drops import DropCounters, DropReason
from udp_proxy.wire.frames import (
    COMMAND,
    CONTROLLER_ID_SIZE,
    FAILSAFE,
    FRAME_SIZES,
    HEADER,
    HELLO,
    LINK_REPORT,
    MAGIC,
    MIN_KEY_BYTES,
    ODOMETRY,
    TAG_SIZE,
    VERSION,
    CommandFrame,
    FailsafeFrame,
    Frame,
    FrameType,
    HelloFrame,
    HelloState,
    LinkReportFrame,
    OdometryFrame,
    frame_type,
)
from udp_proxy.wire.replay import ReplayWindow

_MIN_FRAME = min(FRAME_SIZES.values())
_SIZES = {int(kind): size for kind, size in FRAME_SIZES.items()}
_HELLO_RESERVED = bytes(HELLO.size - 1)


def tag(key: bytes, body: bytes | memoryview) -> bytes:
    """Return the truncated HMAC-SHA256 that authenticates ``body`` under ``key``."""
    return hmac.digest(key, body, "sha256")[:TAG_SIZE]


def encode(frame: Frame, key: bytes) -> bytes:
    """Serialise and authenticate a frame.

    Raises ValueError for a frame no receiver would accept (a non-finite float, an integer
    out of range, a controller id longer than 32 UTF-8 bytes) and for a key shorter than
    32 bytes: those are the sender's bugs, better caught where they happen.
    """
    _check_key(key)
    try:
        body = HEADER.pack(
            MAGIC, VERSION, frame_type(frame), frame.agent_id, frame.sequence, frame.sent_ns
        ) + _pack_payload(frame)
    except struct.error as error:
        raise ValueError(f"cannot encode {type(frame).__name__}: {error}") from error
    return body + tag(key, body)


def _pack_payload(frame: Frame) -> bytes:
    if isinstance(frame, OdometryFrame):
        values = (*frame.position, *frame.velocity, *frame.orientation, *frame.angular_velocity)
        _check_finite(values, "odometry")
        return ODOMETRY.pack(*values)
    if isinstance(frame, CommandFrame):
        _check_finite((frame.roll, frame.pitch, frame.yaw_rate, frame.thrust), "command")
        return COMMAND.pack(
            frame.roll,
            frame.pitch,
            frame.yaw_rate,
            frame.thrust,
            frame.odom_sequence,
            frame.odom_sent_ns,
            frame.odom_received_ns,
            frame.generation,
            _pack_controller_id(frame.controller_id),
        )
    if isinstance(frame, FailsafeFrame):
        settings = (frame.hold_after, frame.land_after, frame.descent_rate, frame.max_command_age)
        _check_finite(settings, "failsafe")
        return FAILSAFE.pack(*settings)
    if isinstance(frame, LinkReportFrame):
        return LINK_REPORT.pack(
            frame.commands_received,
            frame.commands_expected,
            frame.command_sequence,
            frame.round_trip_ns,
            frame.downlink_ns,
        )
    return HELLO.pack(HelloState(frame.state), _HELLO_RESERVED)


def _pack_controller_id(controller_id: str) -> bytes:
    raw = controller_id.encode("utf-8")
    if len(raw) > CONTROLLER_ID_SIZE or b"\0" in raw:
        raise ValueError(
            f"controller id must be at most {CONTROLLER_ID_SIZE} UTF-8 bytes without NUL, "
            f"got {controller_id!r}"
        )
    return raw


def _check_finite(values: tuple[float, ...], what: str) -> None:
    if not all(map(math.isfinite, values)):
        raise ValueError(f"{what} frame has a non-finite value: {tuple(values)}")


def _check_key(key: bytes) -> None:
    if len(key) < MIN_KEY_BYTES:
        raise ValueError(f"link key is {len(key)} bytes; at least {MIN_KEY_BYTES} are required")


def decode(
    frame: bytes | bytearray | memoryview,
    key: bytes,
    replay_window: ReplayWindow,
    *,
    expect: frozenset[FrameType] | None = None,
    agent_id: int | None = None,
) -> Frame | DropReason:
    """`verify` one datagram and, if it passed, commit its sequence to ``replay_window``."""
    result = verify(frame, key, replay_window, expect=expect, agent_id=agent_id)
    if not isinstance(result, DropReason):
        replay_window.commit(result.agent_id, frame_type(result), result.sequence)
    return result


def verify(
    frame: bytes | bytearray | memoryview,
    key: bytes,
    replay_window: ReplayWindow,
    *,
    expect: frozenset[FrameType] | None = None,
    agent_id: int | None = None,
) -> Frame | DropReason:
    """Verify and parse one received datagram, or return why it must be dropped.

    Changes no state, the replay window included: the caller commits the sequence of a
    frame it accepts (`ReplayWindow.commit`) after its own checks, so only accepted frames
    advance the window.

    ``expect`` restricts the frame types this end accepts (an agent takes only commands, the
    proxy only odometry, hello and link reports) and ``agent_id`` the agent a frame must
    concern, so a valid frame reflected to the wrong end is refused before it touches the
    replay window.
    Never raises on any ``frame`` bytes; raises ValueError only for a key under 32 bytes.
    """
    _check_key(key)
    data = bytes(frame)
    reason = _check_structure(data)
    if reason is not None:
        return reason
    body, received_tag = data[:-TAG_SIZE], data[-TAG_SIZE:]
    if not hmac.compare_digest(tag(key, body), received_tag):
        return DropReason.BAD_TAG
    parsed = _parse(body)
    if isinstance(parsed, DropReason):
        return parsed
    if not within(parsed):
        return DropReason.OUT_OF_BOUNDS
    kind = frame_type(parsed)
    if expect is not None and kind not in expect:
        return DropReason.UNEXPECTED_TYPE
    if agent_id is not None and parsed.agent_id != agent_id:
        return DropReason.WRONG_AGENT
    refused = replay_window.check(parsed.agent_id, kind, parsed.sequence)
    return parsed if refused is None else refused


def _check_structure(data: bytes) -> DropReason | None:
    if len(data) < _MIN_FRAME:
        return DropReason.WRONG_LENGTH
    if data[0:2] != MAGIC:
        return DropReason.BAD_MAGIC
    if data[2] != VERSION:
        return DropReason.UNKNOWN_VERSION
    size = _SIZES.get(data[3])
    if size is None:
        return DropReason.UNKNOWN_TYPE
    if len(data) != size:
        return DropReason.WRONG_LENGTH
    return None


def _parse(body: bytes) -> Frame | DropReason:
    _, _, kind, agent_id, sequence, sent_ns = HEADER.unpack_from(body)
    offset = HEADER.size
    if kind == FrameType.ODOMETRY:
        values = ODOMETRY.unpack_from(body, offset)
        if not all(map(math.isfinite, values)):
            return DropReason.NON_FINITE
        return OdometryFrame(
            agent_id, sequence, sent_ns, values[0:3], values[3:6], values[6:10], values[10:13]
        )
    if kind == FrameType.COMMAND:
        return _parse_command(body, offset, agent_id, sequence, sent_ns)
    if kind == FrameType.LINK_REPORT:
        return LinkReportFrame(agent_id, sequence, sent_ns, *LINK_REPORT.unpack_from(body, offset))
    if kind == FrameType.FAILSAFE:
        values = FAILSAFE.unpack_from(body, offset)
        if not all(map(math.isfinite, values)):
            return DropReason.NON_FINITE
        return FailsafeFrame(agent_id, sequence, sent_ns, *values)
    state, reserved = HELLO.unpack_from(body, offset)
    if state not in HelloState._value2member_map_ or reserved != _HELLO_RESERVED:
        return DropReason.MALFORMED
    return HelloFrame(agent_id, sequence, sent_ns, HelloState(state))


def _parse_command(
    body: bytes, offset: int, agent_id: int, sequence: int, sent_ns: int
) -> CommandFrame | DropReason:
    (
        roll,
        pitch,
        yaw_rate,
        thrust,
        odom_sequence,
        odom_sent_ns,
        odom_received_ns,
        generation,
        raw_id,
    ) = COMMAND.unpack_from(body, offset)
    if not all(map(math.isfinite, (roll, pitch, yaw_rate, thrust))):
        return DropReason.NON_FINITE
    name = raw_id.rstrip(b"\0")
    if b"\0" in name:
        return DropReason.MALFORMED
    try:
        controller_id = name.decode("utf-8")
    except UnicodeDecodeError:
        return DropReason.MALFORMED
    return CommandFrame(
        agent_id,
        sequence,
        sent_ns,
        roll,
        pitch,
        yaw_rate,
        thrust,
        odom_sequence,
        odom_sent_ns,
        odom_received_ns,
        generation,
        controller_id,
    )


@dataclass
class Receiver:
    """One receiving end: its key, replay windows, accepted types and drop counters."""

    key: bytes
    expect: frozenset[FrameType] | None = None
    agent_id: int | None = None
    window: ReplayWindow = field(default_factory=ReplayWindow)
    counters: DropCounters = field(default_factory=DropCounters)
    accepted: int = 0

    def accept(self, data: bytes | bytearray | memoryview) -> Frame | None:
        """Return the verified frame (committed to the window), or None after counting why
        it was dropped."""
        frame = self.verify(data)
        if frame is not None:
            self.commit(frame)
        return frame

    def verify(self, data: bytes | bytearray | memoryview) -> Frame | None:
        """Return the verified frame without committing it, or None after counting why it
        was dropped; either way the window is unchanged."""
        result = verify(data, self.key, self.window, expect=self.expect, agent_id=self.agent_id)
        if isinstance(result, DropReason):
            self.counters.add(result)
            return None
        return result

    def commit(self, frame: Frame) -> None:
        """Accept a verified frame the caller's own checks passed too: it advances the
        window, so its sequence (and any below the window) is refused from now on."""
        self.window.commit(frame.agent_id, frame_type(frame), frame.sequence)
        self.accepted += 1

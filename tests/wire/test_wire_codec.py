"""The codec: round trips, and every way a damaged or misdirected frame is dropped."""

from __future__ import annotations

import dataclasses
import math
import struct

import pytest
from wire_samples import (
    COMMAND,
    HELLO,
    KEY,
    LINK_REPORT,
    ODOMETRY,
    OTHER_KEY,
    SAMPLES,
    odometry_payload,
    signed,
)

from udp_proxy.wire import (
    FRAME_SIZES,
    DropCounters,
    DropReason,
    Frame,
    FrameType,
    Receiver,
    ReplayWindow,
    decode,
    encode,
)
from udp_proxy.wire.frames import frame_type


@pytest.mark.parametrize("frame", SAMPLES, ids=lambda f: type(f).__name__)
def test_round_trip(frame: Frame) -> None:
    data = encode(frame, KEY)
    assert decode(data, KEY, ReplayWindow()) == frame


def test_frame_sizes_match_the_documented_layout() -> None:
    assert FRAME_SIZES == {
        FrameType.ODOMETRY: 144,
        FrameType.COMMAND: 136,
        FrameType.HELLO: 48,
        FrameType.LINK_REPORT: 80,
        FrameType.FAILSAFE: 72,
    }
    for frame in SAMPLES:
        assert len(encode(frame, KEY)) == FRAME_SIZES[frame_type(frame)]


@pytest.mark.parametrize("frame", SAMPLES, ids=lambda f: type(f).__name__)
def test_every_truncation_and_an_extension_is_rejected(frame: Frame) -> None:
    data = encode(frame, KEY)
    window = ReplayWindow()
    for length in range(len(data)):
        assert decode(data[:length], KEY, window) is DropReason.WRONG_LENGTH
    assert decode(data + b"\0", KEY, window) is DropReason.WRONG_LENGTH
    assert decode(data, KEY, window) == frame, "rejected frames must not touch the window"


@pytest.mark.parametrize("frame", SAMPLES, ids=lambda f: type(f).__name__)
def test_every_single_bit_flip_is_rejected(frame: Frame) -> None:
    data = encode(frame, KEY)
    window = ReplayWindow()
    for bit in range(len(data) * 8):
        damaged = bytearray(data)
        damaged[bit // 8] ^= 1 << (bit % 8)
        assert isinstance(decode(damaged, KEY, window), DropReason), f"bit {bit} accepted"
    assert decode(data, KEY, window) == frame


def test_wrong_key_is_a_bad_tag() -> None:
    assert decode(encode(COMMAND, OTHER_KEY), KEY, ReplayWindow()) is DropReason.BAD_TAG


@pytest.mark.parametrize(
    ("frame", "reason"),
    [
        (signed(1, 1, 1, odometry_payload(), magic=b"XX"), DropReason.BAD_MAGIC),
        (signed(1, 1, 1, odometry_payload(), version=2), DropReason.UNKNOWN_VERSION),
        (signed(9, 1, 1, odometry_payload()), DropReason.UNKNOWN_TYPE),
        (signed(3, 1, 1, odometry_payload()), DropReason.WRONG_LENGTH),
        (signed(1, 1, 1, odometry_payload(math.nan)), DropReason.NON_FINITE),
        (signed(1, 1, 1, odometry_payload(0.0, math.inf)), DropReason.NON_FINITE),
        (signed(3, 1, 1, bytes([7]) + bytes(7)), DropReason.MALFORMED),
        (signed(3, 1, 1, bytes([1, 0, 0, 1, 0, 0, 0, 0])), DropReason.MALFORMED),
    ],
    ids=[
        "magic",
        "version",
        "type",
        "length-for-type",
        "nan",
        "inf",
        "hello-state",
        "hello-reserved",
    ],
)
def test_each_check_rejects_an_otherwise_valid_frame(frame: bytes, reason: DropReason) -> None:
    assert decode(frame, KEY, ReplayWindow()) is reason


OUT_OF_BOUNDS = [
    dataclasses.replace(ODOMETRY, agent_id=0),
    dataclasses.replace(ODOMETRY, sequence=2**63),
    dataclasses.replace(ODOMETRY, sent_ns=2**62),
    dataclasses.replace(ODOMETRY, sent_ns=-1),
    dataclasses.replace(ODOMETRY, position=(1e6, 0.0, 0.0)),
    dataclasses.replace(ODOMETRY, velocity=(0.0, 0.0, -101.0)),
    dataclasses.replace(ODOMETRY, orientation=(0.0, 0.0, 0.0, 0.0)),
    dataclasses.replace(ODOMETRY, angular_velocity=(0.0, 1e3, 0.0)),
    dataclasses.replace(COMMAND, roll=2.0),
    dataclasses.replace(COMMAND, yaw_rate=-21.0),
    dataclasses.replace(COMMAND, thrust=-1.0),
    dataclasses.replace(COMMAND, odom_sent_ns=2**62),
    dataclasses.replace(COMMAND, generation=2**63),
    dataclasses.replace(HELLO, sent_ns=2**63 - 1),
    dataclasses.replace(LINK_REPORT, round_trip_ns=2**62),
    dataclasses.replace(LINK_REPORT, round_trip_ns=-1),
    dataclasses.replace(LINK_REPORT, downlink_ns=-(2**62)),
    dataclasses.replace(LINK_REPORT, commands_expected=2**63),
]


@pytest.mark.parametrize("frame", OUT_OF_BOUNDS, ids=lambda f: type(f).__name__)
def test_a_signed_frame_with_a_field_out_of_bounds_is_dropped_and_counted(frame: Frame) -> None:
    """F2: every numeric field has documented bounds (udp_proxy/wire/bounds.py)."""
    receiver = Receiver(KEY)
    assert receiver.accept(encode(frame, KEY)) is None
    assert receiver.counters.out_of_bounds == 1
    assert receiver.window.highest() == {}


@pytest.mark.parametrize("raw_id", [b"\xff\xfe" + bytes(30), b"ab\0cd" + bytes(27)])
def test_a_bad_controller_id_is_malformed(raw_id: bytes) -> None:
    payload = struct.pack("<4dQqqQ32s", 0.0, 0.0, 0.0, 9.81, 0, 0, 0, 0, raw_id)
    assert decode(signed(2, 1, 1, payload), KEY, ReplayWindow()) is DropReason.MALFORMED


def test_a_non_finite_command_is_rejected() -> None:
    payload = struct.pack("<4dQqqQ32s", 0.0, math.nan, 0.0, 9.81, 0, 0, 0, 0, b"c")
    assert decode(signed(2, 1, 1, payload), KEY, ReplayWindow()) is DropReason.NON_FINITE


def test_the_encoder_refuses_frames_no_receiver_would_accept() -> None:
    with pytest.raises(ValueError, match="non-finite"):
        encode(dataclasses.replace(COMMAND, thrust=math.nan), KEY)
    with pytest.raises(ValueError, match="controller id"):
        encode(dataclasses.replace(COMMAND, controller_id="x" * 33), KEY)
    with pytest.raises(ValueError, match="cannot encode"):
        encode(dataclasses.replace(COMMAND, agent_id=-1), KEY)
    with pytest.raises(ValueError, match="at least 32"):
        encode(COMMAND, b"short")


def test_type_and_agent_restrictions() -> None:
    window = ReplayWindow()
    commands_only = frozenset({FrameType.COMMAND})
    odometry = encode(ODOMETRY, KEY)
    assert decode(odometry, KEY, window, expect=commands_only) is DropReason.UNEXPECTED_TYPE
    command = encode(COMMAND, KEY)
    assert decode(command, KEY, window, agent_id=8) is DropReason.WRONG_AGENT
    assert decode(command, KEY, window, expect=commands_only, agent_id=7) == COMMAND
    assert decode(odometry, KEY, window) == ODOMETRY, "refused frames must not touch the window"


def test_the_proxy_accepts_link_reports_and_an_agent_refuses_them() -> None:
    proxy_side = frozenset({FrameType.ODOMETRY, FrameType.HELLO, FrameType.LINK_REPORT})
    data = encode(LINK_REPORT, KEY)
    assert decode(data, KEY, ReplayWindow(), expect=proxy_side) == LINK_REPORT
    agent_side = frozenset({FrameType.COMMAND})
    assert decode(data, KEY, ReplayWindow(), expect=agent_side) is DropReason.UNEXPECTED_TYPE


def test_link_report_layout_matches_the_readme() -> None:
    data = encode(LINK_REPORT, KEY)
    assert data[3] == 4
    assert struct.unpack_from("<QQQqq", data, 24) == (480, 500, 55, 41_000_000, -3_000_000)


def test_replayed_frames_are_dropped() -> None:
    window = ReplayWindow()
    data = encode(COMMAND, KEY)
    assert decode(data, KEY, window) == COMMAND
    assert decode(data, KEY, window) is DropReason.REPLAYED


def test_verify_changes_no_state_and_only_a_commit_advances_the_window() -> None:
    """F1: a frame the receiver drops after the codec's checks must not move its window."""
    receiver = Receiver(KEY)
    far = dataclasses.replace(COMMAND, sequence=10**12)
    assert receiver.verify(encode(far, KEY)) == far
    assert receiver.window.highest() == {}, "verified but not committed"
    near = dataclasses.replace(COMMAND, sequence=5)
    assert receiver.accept(encode(near, KEY)) == near
    assert receiver.verify(encode(near, KEY)) is None
    assert receiver.counters.replayed == 1
    assert receiver.window.highest() == {(COMMAND.agent_id, FrameType.COMMAND): 5}


def test_old_frames_outside_the_window_are_dropped() -> None:
    window = ReplayWindow(size=64)
    newest = dataclasses.replace(COMMAND, sequence=1_000)
    assert decode(encode(newest, KEY), KEY, window) == newest
    old = dataclasses.replace(COMMAND, sequence=1_000 - 64)
    assert decode(encode(old, KEY), KEY, window) is DropReason.TOO_OLD
    edge = dataclasses.replace(COMMAND, sequence=1_000 - 63)
    assert decode(encode(edge, KEY), KEY, window) == edge


def test_reordered_frames_within_the_window_are_accepted_once() -> None:
    window = ReplayWindow(size=1024)
    order = [10, 13, 11, 1000, 12, 500, 11, 13]
    results = [
        decode(encode(dataclasses.replace(COMMAND, sequence=s), KEY), KEY, window) for s in order
    ]
    accepted = [r.sequence for r in results if not isinstance(r, DropReason)]
    assert accepted == [10, 13, 11, 1000, 12, 500]
    assert results[-2:] == [DropReason.REPLAYED, DropReason.REPLAYED]


def test_windows_are_separate_per_agent_and_type() -> None:
    window = ReplayWindow()
    frames: list[Frame] = [
        COMMAND,
        dataclasses.replace(COMMAND, agent_id=8),
        dataclasses.replace(ODOMETRY, sequence=COMMAND.sequence),
    ]
    assert [decode(encode(f, KEY), KEY, window) for f in frames] == frames


def test_receiver_counts_each_drop_reason() -> None:
    receiver = Receiver(KEY, expect=frozenset({FrameType.COMMAND}), agent_id=7)
    data = encode(COMMAND, KEY)
    inputs = [data, data, b"junk", encode(COMMAND, OTHER_KEY), encode(ODOMETRY, KEY)]
    assert [receiver.accept(d) for d in inputs] == [COMMAND, None, None, None, None]
    assert receiver.accepted == 1
    assert receiver.counters == DropCounters(
        replayed=1, wrong_length=1, bad_tag=1, unexpected_type=1
    )
    assert receiver.counters.total() == 4


def test_drop_counters_have_one_field_per_reason() -> None:
    assert list(DropCounters().as_dict()) == [reason.value for reason in DropReason]


def test_known_answer_vector() -> None:
    """Pin the bytes so another implementation (the proxy, firmware) can check itself."""
    assert encode(HELLO, KEY).hex() == (
        "4346010307000000e703000000000000"  # magic, version 1, hello, agent 7, sequence 999
        "00002a36fe9c97170100000000000000"  # sent_ns, state join, 7 reserved zero bytes
        "35da499e2f1cf34bcfa985bdbc51ceea"  # HMAC-SHA256(key 00 01 .. 1f)[:16]
    )

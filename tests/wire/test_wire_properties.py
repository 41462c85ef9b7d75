"""Property tests: round trips over random field values, and the replay window against a model."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st
from wire_samples import KEY

from udp_proxy.wire import (
    CommandFrame,
    DropReason,
    FrameType,
    HelloFrame,
    HelloState,
    LinkReportFrame,
    OdometryFrame,
    ReplayWindow,
    bounds,
    decode,
    encode,
)

u32 = st.integers(0, 2**32 - 1)
u64 = st.integers(0, 2**64 - 1)
i64 = st.integers(-(2**63), 2**63 - 1)
real = st.floats(allow_nan=False, allow_infinity=False)
vector3 = st.tuples(real, real, real)
controller_ids = st.text(
    st.characters(exclude_characters="\0", exclude_categories=["Cs"]), max_size=32
).filter(lambda text: len(text.encode("utf-8")) <= 32)

odometry_frames = st.builds(
    OdometryFrame, u32, u64, i64, vector3, vector3, st.tuples(real, real, real, real), vector3
)
command_frames = st.builds(
    CommandFrame, u32, u64, i64, real, real, real, real, u64, i64, i64, u64, controller_ids
)
hello_frames = st.builds(HelloFrame, u32, u64, i64, st.sampled_from(HelloState))
link_report_frames = st.builds(LinkReportFrame, u32, u64, i64, u64, u64, u64, i64, i64)


@given(st.one_of(odometry_frames, command_frames, hello_frames, link_report_frames))
def test_any_valid_frame_round_trips(
    frame: OdometryFrame | CommandFrame | HelloFrame | LinkReportFrame,
) -> None:
    """Any representable frame decodes to itself, or to out_of_bounds exactly when a field
    lies outside its documented bounds."""
    expected = frame if bounds.within(frame) else DropReason.OUT_OF_BOUNDS
    assert decode(encode(frame, KEY), KEY, ReplayWindow()) == expected


agent_ids = st.integers(1, bounds.MAX_AGENT_ID)
sequences = st.integers(0, bounds.MAX_SEQUENCE)
stamps = st.integers(0, bounds.MAX_STAMP_NS)
position = st.floats(-bounds.MAX_POSITION, bounds.MAX_POSITION)
unit = st.floats(-1.0, 1.0)
quaternions = (
    st.tuples(unit, unit, unit, unit)
    .filter(lambda q: sum(c * c for c in q) > 0.5)
    .map(lambda q: tuple(c / sum(x * x for x in q) ** 0.5 for c in q))
)
small = st.floats(-bounds.MAX_VELOCITY, bounds.MAX_VELOCITY)
tilt = st.floats(-bounds.MAX_TILT, bounds.MAX_TILT)
in_bounds_frames = st.one_of(
    st.builds(
        OdometryFrame,
        agent_ids,
        sequences,
        stamps,
        st.tuples(position, position, position),
        st.tuples(small, small, small),
        quaternions,
        st.tuples(small, small, small),
    ),
    st.builds(
        CommandFrame,
        agent_ids,
        sequences,
        stamps,
        tilt,
        tilt,
        st.floats(-bounds.MAX_YAW_RATE, bounds.MAX_YAW_RATE),
        st.floats(0.0, bounds.MAX_THRUST),
        sequences,
        stamps,
        stamps,
        st.integers(0, bounds.MAX_GENERATION),
        controller_ids,
    ),
    st.builds(HelloFrame, agent_ids, sequences, stamps, st.sampled_from(HelloState)),
    st.builds(
        LinkReportFrame,
        agent_ids,
        sequences,
        stamps,
        st.integers(0, bounds.MAX_COUNT),
        st.integers(0, bounds.MAX_COUNT),
        sequences,
        st.integers(0, bounds.MAX_ROUND_TRIP_NS),
        st.integers(-bounds.MAX_DOWNLINK_NS, bounds.MAX_DOWNLINK_NS),
    ),
)


@given(in_bounds_frames)
def test_any_frame_within_the_bounds_round_trips(
    frame: OdometryFrame | CommandFrame | HelloFrame | LinkReportFrame,
) -> None:
    assert decode(encode(frame, KEY), KEY, ReplayWindow()) == frame


@given(st.binary(max_size=300))
def test_arbitrary_bytes_are_dropped_without_raising(data: bytes) -> None:
    assert isinstance(decode(data, KEY, ReplayWindow()), DropReason)


@given(st.lists(st.integers(0, 3000), max_size=200), st.sampled_from([1, 64, 1024]))
def test_replay_window_matches_a_reference_model(sequences: list[int], size: int) -> None:
    window = ReplayWindow(size=size)
    seen: set[int] = set()
    highest: int | None = None
    for sequence in sequences:
        if highest is None or sequence > highest:
            expected = None
        elif highest - sequence >= size:
            expected = DropReason.TOO_OLD
        elif sequence in seen:
            expected = DropReason.REPLAYED
        else:
            expected = None
        assert window.accept(1, FrameType.COMMAND, sequence) == expected
        if expected is None:
            seen.add(sequence)
            highest = sequence if highest is None else max(highest, sequence)

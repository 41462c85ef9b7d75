"""Check that `cdr` puts exactly ROS 2's bytes on the wire (classic CDR, final structs).

`cdr.encode` is what the rclpy transport publishes (serialized, XCDR1, padded to 4 bytes) and
`cdr.decode` what it makes of what it receives; the bytes captured off the loopback interface
are compared with it in test_ros_dds_loopback.py. Here they are checked against rmw_fastrtps_cpp's
own type support (rclpy's serialize_message / deserialize_message) and against an independent
implementation, rosbags' ROS 2 Jazzy type store, in both directions.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import pytest
import ros_samples
from hypothesis import given, settings
from hypothesis import strategies as st
from rclpy.serialization import deserialize_message, serialize_message
from ros_helpers import fleet_typestore, from_rclpy, rosbags_to_dict, to_rclpy, to_rosbags
from rosbags.typesys.store import Typestore

from cnmpc_fleet.ros import fleet_msgs as fm
from cnmpc_fleet.ros import msgs as m
from cnmpc_fleet.ros.backend_rclpy import ros_class
from cnmpc_fleet.ros.cdr import CDR_LE_HEADER, decode, encode


@pytest.fixture(scope="module")
def store() -> Typestore:
    return fleet_typestore()


SAMPLES = list(ros_samples.ALL.items())


@pytest.mark.parametrize(("ros_type", "make"), SAMPLES, ids=[name for name, _ in SAMPLES])
def test_rosbags_decodes_our_bytes(
    ros_type: str, make: Callable[[], Any], store: Typestore
) -> None:
    msg = make()
    data = encode(msg)
    assert data[:4] == CDR_LE_HEADER
    decoded = store.deserialize_cdr(data, ros_type)
    assert rosbags_to_dict(decoded) == dataclasses.asdict(msg)


@pytest.mark.parametrize(("ros_type", "make"), SAMPLES, ids=[name for name, _ in SAMPLES])
def test_we_decode_rosbags_bytes_and_agree_byte_for_byte(
    ros_type: str, make: Callable[[], Any], store: Typestore
) -> None:
    msg = make()
    theirs = bytes(store.serialize_cdr(to_rosbags(msg, store), ros_type))
    assert decode(theirs, type(msg)) == msg
    ours = encode(msg)
    # rosbags pads the end to 4 bytes as Cyclone DDS does; rmw_fastrtps_cpp (and we) do not.
    assert theirs[: len(ours)] == ours
    assert theirs[len(ours) :] == b"\0" * (len(theirs) - len(ours)) and len(theirs) - len(ours) < 4


@pytest.mark.parametrize(("ros_type", "make"), SAMPLES, ids=[name for name, _ in SAMPLES])
def test_rclpy_type_support_reads_our_bytes_and_we_read_its(
    ros_type: str, make: Callable[[], Any]
) -> None:
    """Every message type, custom ones included, through rmw_fastrtps_cpp's serializer."""
    msg = make()
    cls = ros_class(type(msg))
    assert from_rclpy(deserialize_message(encode(msg), cls), type(msg)) == msg
    theirs = serialize_message(to_rclpy(msg))
    assert decode(theirs, type(msg)) == msg
    assert len(theirs) == len(encode(msg))  # padding bytes inside may differ (not zeroed)


def test_wrong_covariance_length_is_refused_naming_the_field() -> None:
    odom = ros_samples.odometry()
    odom.twist.covariance = [0.0] * 35
    with pytest.raises(ValueError, match=r"Odometry\.twist\.covariance needs exactly 36"):
        encode(odom)


def test_wrong_nested_type_is_refused_naming_the_field() -> None:
    odom = ros_samples.odometry()
    odom.pose.pose.position = m.Vector3()  # type: ignore[assignment]
    with pytest.raises(ValueError, match=r"Odometry\.pose\.pose\.position must be Point"):
        encode(odom)


def test_xcdr2_payload_is_refused() -> None:
    with pytest.raises(ValueError, match="XCDR1"):
        decode(b"\x00\x07\x00\x00" + encode(m.String("x"))[4:], m.String)


finite = st.floats(allow_nan=False, allow_infinity=True, width=64)
uint64 = st.integers(0, 2**64 - 1)
uint32 = st.integers(0, 2**32 - 1)
text = st.text(st.characters(codec="utf-8", exclude_characters="\0"), max_size=40)


@settings(max_examples=60, deadline=None)
@given(
    x=finite,
    cov=st.lists(finite, min_size=36, max_size=36),
    frame=text,
    sec=st.integers(-(2**31), 2**31 - 1),
    nanosec=uint32,
)
def test_odometry_round_trips_through_rosbags(
    x: float, cov: list[float], frame: str, sec: int, nanosec: int
) -> None:
    store = fleet_typestore()
    msg = ros_samples.odometry(x=x)
    msg.header = m.Header(stamp=m.Time(sec, nanosec), frame_id=frame)
    msg.pose.covariance = cov
    decoded = store.deserialize_cdr(encode(msg), "nav_msgs/msg/Odometry")
    assert rosbags_to_dict(decoded) == dataclasses.asdict(msg)


@settings(max_examples=60, deadline=None)
@given(
    generation=uint64,
    names=st.lists(text, max_size=4),
    agents=st.lists(st.lists(uint32, max_size=6), min_size=4, max_size=4),
)
def test_assignment_round_trips_through_rosbags(
    generation: int, names: list[str], agents: list[list[int]]
) -> None:
    store = fleet_typestore()
    msg = fm.Assignment(
        generation=generation,
        fleet="f",
        controllers=[fm.ControllerAssignment(n, a) for n, a in zip(names, agents, strict=False)],
    )
    data = encode(msg)
    assert rosbags_to_dict(store.deserialize_cdr(data, fm.Assignment.__ros_type__)) == (
        dataclasses.asdict(msg)
    )
    theirs = bytes(store.serialize_cdr(to_rosbags(msg, store), fm.Assignment.__ros_type__))
    assert decode(theirs, fm.Assignment) == msg

"""Exchange messages over rclpy on Fast DDS on loopback: in one process, and with another.

Each Transport is a participant of its own; the tests that must cross processes use a
`dds_peer.py` subprocess. Packet capture (root, as in CI) shows the exact bytes on the wire and
that none of them left through another interface; the sockets of both processes are read from
/proc and every one must be bound to a loopback address.
"""

from __future__ import annotations

import gc
import ipaddress
import json
import os
import subprocess
import sys
import threading
from collections.abc import Callable, Iterator
from typing import Any, TypeVar

import pytest
import ros_samples
from ros_helpers import TIMEOUT_S, Inbox, fleet_typestore, wait_until
from ros_netcheck import RtpsCapture, UdpSocket, domain_ports, udp_sockets, user_data_payloads
from ros_peer import Peer, python_env

from cnmpc_fleet.ros import fleet_msgs as fm
from cnmpc_fleet.ros import msgs as m
from cnmpc_fleet.ros.cdr import CDR_LE_HEADER, encode
from cnmpc_fleet.ros.dds_env import LOOPBACK_PROFILE, PROFILES_ENV, USER_CHOICES
from cnmpc_fleet.ros.transport import LATCHED, Publisher, Transport, domain_id_from, open_transport

pytestmark = pytest.mark.dds

T = TypeVar("T")
DOMAIN_ID = domain_id_from(os.environ)
ODOM_ECHO = ("echo", "/uav7/odometry", "/uav7/odometry_echo", "cnmpc_fleet.ros.msgs:Odometry")


@pytest.fixture
def pair() -> Iterator[tuple[Transport, Transport]]:
    with open_transport("node_a") as a, open_transport("node_b") as b:
        yield a, b


@pytest.fixture
def transport() -> Iterator[Transport]:
    with open_transport("test_node") as node:
        yield node


@pytest.fixture(scope="module")
def echo_peer() -> Iterator[Peer]:
    with Peer(*ODOM_ECHO) as peer:
        yield peer


def publish_until(
    publisher: Publisher[T], msg: T, inbox: Inbox[T], match: Callable[[T], bool]
) -> T:
    """Publish `msg` every 0.2 s until `inbox` holds a match: volatile topics drop messages
    published before the far side has matched, and we cannot see when the peer's echo has."""
    wait_until(lambda: publisher.subscription_count() >= 1, what="the peer to match")
    for _ in range(int(TIMEOUT_S / 0.2)):
        publisher.publish(msg)
        try:
            return inbox.wait_for(match, timeout=0.2)
        except AssertionError:
            continue
    raise AssertionError("no echo received")


def test_odometry_round_trip_in_process(pair: tuple[Transport, Transport]) -> None:
    a, b = pair
    inbox: Inbox[m.Odometry] = Inbox()
    b.subscribe("/uav7/odometry", m.Odometry, inbox)
    publisher = a.publisher("/uav7/odometry", m.Odometry)
    wait_until(lambda: publisher.subscription_count() >= 1, what="discovery")
    sent = ros_samples.odometry()
    publisher.publish(sent)
    received = inbox.wait_for()
    assert received == sent
    assert received is not sent
    assert threading.current_thread().name not in inbox.threads
    assert inbox.threads == {"rclpy-executor-node_b"}


def test_latched_assignment_reaches_late_subscriber(pair: tuple[Transport, Transport]) -> None:
    a, b = pair
    publisher = a.publisher("/fleet/assignment", fm.Assignment, LATCHED)
    publisher.publish(fm.Assignment(generation=16, fleet="demo"))
    latest = ros_samples.assignment()
    publisher.publish(latest)
    inbox: Inbox[fm.Assignment] = Inbox()
    b.subscribe("/fleet/assignment", fm.Assignment, inbox, LATCHED)
    assert inbox.wait_for() == latest
    assert [a.generation for a in inbox.items] == [latest.generation]


def test_dropped_publisher_object_keeps_serving_latched_data(
    pair: tuple[Transport, Transport],
) -> None:
    """The transport owns its endpoints (as an rclpy node does); dropping the handle is fine."""
    a, b = pair
    a.publisher("/fleet/assignment", fm.Assignment, LATCHED).publish(ros_samples.assignment())
    gc.collect()
    inbox: Inbox[fm.Assignment] = Inbox()
    b.subscribe("/fleet/assignment", fm.Assignment, inbox, LATCHED)
    assert inbox.wait_for() == ros_samples.assignment()


def test_latched_assignment_reaches_late_subscriber_in_another_process(
    transport: Transport,
) -> None:
    with Peer("latch", "/fleet/assignment", fm.Assignment.__ros_type__):
        inbox: Inbox[fm.Assignment] = Inbox()
        transport.subscribe("/fleet/assignment", fm.Assignment, inbox, LATCHED)
        assert inbox.wait_for() == ros_samples.assignment()


def test_raising_callback_does_not_stop_delivery(pair: tuple[Transport, Transport]) -> None:
    a, b = pair
    inbox: Inbox[m.UInt32] = Inbox()

    def fragile(msg: m.UInt32) -> None:
        inbox(msg)
        if msg.data == 1:
            raise RuntimeError("boom")

    b.subscribe("/counter", m.UInt32, fragile)
    publisher = a.publisher("/counter", m.UInt32)
    wait_until(lambda: publisher.subscription_count() >= 1, what="discovery")
    publisher.publish(m.UInt32(1))
    publisher.publish(m.UInt32(2))
    inbox.wait_for(lambda msg: msg.data == 2)


def test_closed_subscription_gets_nothing_more(pair: tuple[Transport, Transport]) -> None:
    a, b = pair
    closed: Inbox[m.String] = Inbox()
    still_open: Inbox[m.String] = Inbox()
    subscription = b.subscribe("/chatter", m.String, closed)
    b.subscribe("/chatter", m.String, still_open)
    publisher = a.publisher("/chatter", m.String)
    wait_until(lambda: publisher.subscription_count() >= 2, what="discovery")
    subscription.close()
    publisher.publish(m.String("after close"))
    still_open.wait_for()
    assert closed.items == []


def test_odometry_round_trip_through_another_process(echo_peer: Peer, transport: Transport) -> None:
    inbox: Inbox[m.Odometry] = Inbox()
    transport.subscribe("/uav7/odometry_echo", m.Odometry, inbox)
    publisher = transport.publisher("/uav7/odometry", m.Odometry)
    sent = ros_samples.odometry(x=3.0625)
    assert publish_until(publisher, sent, inbox, lambda o: o == sent) == sent


def test_bytes_on_the_loopback_wire_are_ros2_cdr(echo_peer: Peer, transport: Transport) -> None:
    capture = RtpsCapture(domain_ports(DOMAIN_ID))
    try:
        capture.__enter__()
    except PermissionError:
        pytest.skip("capturing packets needs CAP_NET_RAW (root)")
    try:
        inbox: Inbox[m.Odometry] = Inbox()
        transport.subscribe("/uav7/odometry_echo", m.Odometry, inbox)
        publisher = transport.publisher("/uav7/odometry", m.Odometry)
        sent = ros_samples.odometry(x=42.125)
        publish_until(publisher, sent, inbox, lambda o: o == sent)
        expected = encode(sent)

        def on_wire() -> list[bytes]:
            return [
                payload
                for packet in capture.snapshot()
                if packet.interface == "lo"
                for payload in user_data_payloads(packet.payload)
                if payload == expected
            ]

        wait_until(lambda: len(on_wire()) > 0, what="the odometry DATA on lo")
    finally:
        capture.__exit__(None, None, None)
    wire = on_wire()[0]
    assert wire[:4] == CDR_LE_HEADER
    decoded = fleet_typestore().deserialize_cdr(wire, "nav_msgs/msg/Odometry")
    assert decoded.pose.pose.position.x == 42.125  # type: ignore[attr-defined]
    assert decoded.child_frame_id == sent.child_frame_id  # type: ignore[attr-defined]

    packets = capture.snapshot()
    assert packets, "no RTPS seen at all"
    off_loopback = [p for p in packets if p.interface != "lo"]
    assert off_loopback == [], "DDS traffic left through a non-loopback interface"
    for packet in packets:
        assert ipaddress.ip_address(packet.src).is_loopback, packet
        assert ipaddress.ip_address(packet.dst).is_loopback, packet


def assert_loopback_sockets(sockets: list[UdpSocket], who: str) -> None:
    """Assert every socket of a process is bound to a loopback address (none to 0.0.0.0)."""
    assert sockets, f"{who}: no UDP sockets found"
    off = [s for s in sockets if not s.loopback]
    assert off == [], f"{who}: sockets bound off loopback: {off}"
    ports = domain_ports(DOMAIN_ID)
    assert any(s.port in ports for s in sockets), f"{who}: no socket on the domain's ports"
    assert ports.start not in {s.port for s in sockets}, f"{who}: multicast discovery port open"


def test_dds_sockets_are_loopback_only(echo_peer: Peer, transport: Transport) -> None:
    assert_loopback_sockets(udp_sockets(), "this process")
    assert_loopback_sockets(echo_peer.sockets, "the peer process")


DEFAULTS_SCRIPT = """
import json, os
from cnmpc_fleet.ros.transport import open_transport
from ros_netcheck import udp_sockets
with open_transport("defaults"):
    sockets = [[s.family, s.address, s.port] for s in udp_sockets()]
    print(json.dumps({"profile": os.environ.get("FASTRTPS_DEFAULT_PROFILES_FILE"),
                      "sockets": sockets}))
"""


def test_with_no_discovery_chosen_the_shipped_profile_applies_quietly() -> None:
    """The user set none of the discovery variables: open_transport selects the profile, Fast
    DDS parses it without a word on stderr, and every socket is on loopback."""
    result = subprocess.run(
        [sys.executable, "-c", DEFAULTS_SCRIPT],
        env=python_env(**dict.fromkeys(USER_CHOICES)),
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    assert result.stderr == ""
    report: dict[str, Any] = json.loads(result.stdout)
    assert report["profile"] == str(LOOPBACK_PROFILE)
    assert_loopback_sockets([UdpSocket(*s) for s in report["sockets"]], "default process")


def test_a_profile_of_the_users_own_is_left_alone(tmp_path: Any) -> None:
    mine = tmp_path / "mine.xml"
    mine.write_text(LOOPBACK_PROFILE.read_text())
    result = subprocess.run(
        [sys.executable, "-c", DEFAULTS_SCRIPT],
        env=python_env(**{**dict.fromkeys(USER_CHOICES), PROFILES_ENV: str(mine)}),
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout)["profile"] == str(mine)


def test_misuse_is_refused_with_clear_errors() -> None:
    node = open_transport("misuse")
    publisher = node.publisher("/chatter", m.String)
    with pytest.raises(TypeError, match="/chatter carries String"):
        publisher.publish(m.UInt32(1))  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="/chatter already carries std_msgs/msg/String"):
        node.publisher("/chatter", m.UInt32)
    node.close()
    with pytest.raises(RuntimeError, match="'misuse' is closed"):
        publisher.publish(m.String("late"))
    node.close()

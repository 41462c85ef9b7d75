"""The pure core: frames to ROS messages, commands to frames, every drop counted by reason."""

from __future__ import annotations

import dataclasses
import math

import pytest
from hypothesis import given
from hypothesis import strategies as st
from proxy_samples import (
    AGENT,
    ELSEWHERE,
    KEY,
    MS,
    T0,
    assignment,
    command,
    hello,
    odometry,
    report,
)

from cnmpc_fleet.command_auth import sign, verified
from cnmpc_fleet.ros.fleet_msgs import AttitudeThrustCommand
from cnmpc_fleet.ros.msgs import Time
from cnmpc_fleet.ros.odometry import rotate, world_velocity
from cnmpc_fleet.spec.model import FailsafeSpec
from udp_proxy.core import CoreConfig, ProxyCore, UplinkDrop
from udp_proxy.routing import CommandDrop, Pair
from udp_proxy.translate import odometry_message
from udp_proxy.wire import (
    CommandFrame,
    FailsafeFrame,
    FrameType,
    HelloState,
    Receiver,
    encode,
)

unit = st.floats(-1.0, 1.0)


@given(st.tuples(unit, unit, unit, unit).filter(lambda q: sum(c * c for c in q) > 0.1))
def test_odometry_twist_is_in_the_body_and_converts_back(q: tuple[float, ...]) -> None:
    norm = math.sqrt(sum(c * c for c in q))
    w, x, y, z = (c / norm for c in q)
    frame = dataclasses.replace(odometry(1), orientation=(w, x, y, z), velocity=(0.3, -1.2, 0.7))
    msg = odometry_message(frame)
    assert world_velocity(msg) == pytest.approx(frame.velocity, abs=1e-9)
    body = msg.twist.twist.linear
    assert math.hypot(body.x, body.y, body.z) == pytest.approx(math.hypot(0.3, -1.2, 0.7))


def test_odometry_message_follows_nav_msgs_conventions() -> None:
    yawed = (math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4))  # 90 deg about z
    frame = dataclasses.replace(odometry(7, agent_id=3), orientation=yawed)
    msg = odometry_message(frame)
    assert (msg.header.frame_id, msg.child_frame_id) == ("world", "uav3/base_link")
    assert msg.header.stamp.to_ns() == T0
    assert (msg.pose.pose.position.x, msg.pose.pose.position.z) == (1.0, 3.0)
    q = msg.pose.pose.orientation
    assert (q.w, q.z) == pytest.approx(yawed[::3])
    v = msg.twist.twist.linear  # flying along world x while facing world y: body -y
    assert (v.x, v.y, v.z) == pytest.approx((0.0, -0.5, 0.0), abs=1e-12)
    assert msg.twist.twist.angular.z == 0.1
    assert msg.pose.covariance == [0.0] * 36 and msg.twist.covariance == [0.0] * 36
    assert rotate(yawed, (1.0, 0.0, 0.0)) == pytest.approx((0.0, 1.0, 0.0))


def ready_core(fleet: str | None = "demo") -> ProxyCore:
    core = ProxyCore(KEY, CoreConfig(fleet=fleet))
    core.on_datagram(encode(hello(99), KEY), AGENT, T0)
    core.on_datagram(encode(odometry(100), KEY), AGENT, T0 + 3 * MS)
    core.on_assignment(assignment(1, {"cnmpc-1": ([1], 1)}))
    return core


def agent_receiver() -> Receiver:
    return Receiver(KEY, expect=frozenset({FrameType.COMMAND}), agent_id=1)


def test_odometry_in_command_out_with_the_odometry_echoed() -> None:
    core = ready_core()
    heard = core.on_datagram(encode(odometry(101, T0 + 20 * MS), KEY), AGENT, T0 + 25 * MS)
    assert heard is not None and heard.odometry is not None
    stamp = heard.odometry.header.stamp.to_ns()
    out = core.on_command(1, command(stamp_ns=stamp), T0 + 30 * MS)
    assert not isinstance(out, CommandDrop)
    assert out.address == AGENT and out.pair == Pair("cnmpc-1", 1)
    frame = agent_receiver().accept(out.datagram)
    assert isinstance(frame, CommandFrame)
    assert (frame.odom_sequence, frame.odom_sent_ns, frame.odom_received_ns) == (
        101,
        T0 + 20 * MS,
        T0 + 25 * MS,
    )
    assert (frame.sent_ns, frame.generation, frame.controller_id) == (T0 + 30 * MS, 1, "cnmpc-1")
    assert (frame.thrust, frame.roll) == (9.81, 0.01)


def test_commands_to_one_agent_are_numbered_consecutively() -> None:
    core = ready_core()
    sequences = []
    for _ in range(3):
        out = core.on_command(1, command(), T0)
        assert not isinstance(out, CommandDrop)
        frame = agent_receiver().accept(out.datagram)
        assert isinstance(frame, CommandFrame)
        sequences.append(frame.sequence)
    assert sequences == [sequences[0], sequences[0] + 1, sequences[0] + 2]


@pytest.mark.parametrize(
    ("msg", "reason"),
    [
        (command(thrust=math.nan), CommandDrop.NON_FINITE),
        (command(controller="x" * 33), CommandDrop.MALFORMED),
        (command(controller="a\0b"), CommandDrop.MALFORMED),
        (command(agent_id=2), CommandDrop.WRONG_AGENT),
        (command(stamp_ns=T0 + 1), CommandDrop.UNKNOWN_ODOMETRY),
        (command(controller="cnmpc-9"), CommandDrop.NOT_OWNER),
        (command(generation=0), CommandDrop.STALE_GENERATION),
    ],
    ids=["nan", "long-id", "nul-in-id", "agent", "odometry", "owner", "generation"],
)
def test_each_bad_command_is_dropped_and_counted(
    msg: AttitudeThrustCommand, reason: CommandDrop
) -> None:
    core = ready_core()
    assert core.on_command(1, msg, T0) is reason
    assert core.snapshot().stats.dropped == {reason: 1}


def test_no_assignment_and_unknown_agent() -> None:
    core = ProxyCore(KEY)
    core.on_datagram(encode(odometry(100), KEY), AGENT, T0)
    assert core.on_command(1, command(), T0) is CommandDrop.NO_ASSIGNMENT
    assert core.on_command(2, command(agent_id=2), T0) is CommandDrop.UNKNOWN_AGENT


def test_a_failed_check_never_switches_the_agent_over() -> None:
    core = ready_core()
    assert not isinstance(core.on_command(1, command(), T0), CommandDrop)
    core.on_assignment(assignment(2, {"cnmpc-2": ([1], 2)}))
    bad = command("cnmpc-2", 2, stamp_ns=T0 - 1)  # the new owner, answering unknown odometry
    assert core.on_command(1, bad, T0) is CommandDrop.UNKNOWN_ODOMETRY
    assert core.router.active[1] == Pair("cnmpc-1", 1)
    assert not isinstance(core.on_command(1, command(), T0), CommandDrop)


def test_forged_corrupted_and_replayed_frames_change_nothing() -> None:
    core = ready_core()
    genuine = encode(odometry(101), KEY)
    core.on_datagram(genuine, AGENT, T0)
    forged = encode(dataclasses.replace(odometry(5000), position=(9.0, 9.0, 9.0)), bytes(32))
    corrupted = bytearray(encode(odometry(5001), KEY))
    corrupted[30] ^= 0x40
    for data in (forged, bytes(corrupted), genuine, b"\x00" * 3):
        assert core.on_datagram(data, ELSEWHERE, T0) is None
    snapshot = core.snapshot()
    assert snapshot.links[0].address == AGENT
    assert (snapshot.codec_drops["bad_tag"], snapshot.codec_drops["replayed"]) == (2, 1)
    assert snapshot.codec_drops["wrong_length"] == 1
    out = core.on_command(1, command(), T0)
    assert not isinstance(out, CommandDrop) and out.address == AGENT


def test_uplink_frames_the_core_cannot_use_are_dropped() -> None:
    core = ProxyCore(KEY, CoreConfig(max_agent_id=10))
    assert core.on_datagram(encode(odometry(1, agent_id=11), KEY), AGENT, T0) is None
    far_future = dataclasses.replace(odometry(2), sent_ns=2**62)
    assert core.on_datagram(encode(far_future, KEY), AGENT, T0) is None
    reflected = CommandFrame(1, 3, T0, 0.0, 0.0, 0.0, 9.81, 1, T0, T0, 1, "x")
    assert core.on_datagram(encode(reflected, KEY), AGENT, T0) is None
    snapshot = core.snapshot()
    assert snapshot.stats.uplink_drops == {UplinkDrop.AGENT_OUT_OF_RANGE: 1}
    assert snapshot.codec_drops["unexpected_type"] == 1
    assert snapshot.codec_drops["out_of_bounds"] == 1
    assert core.links == {}


def test_a_signed_frame_the_core_drops_does_not_lock_the_agent_out() -> None:
    """F1: a dropped frame (bad stamp, id out of range) must not advance the replay window."""
    core = ProxyCore(KEY, CoreConfig(max_agent_id=10))
    assert core.on_datagram(encode(odometry(100), KEY), AGENT, T0) is not None
    bad_stamp = dataclasses.replace(odometry(10**15), sent_ns=2**62)
    assert core.on_datagram(encode(bad_stamp, KEY), ELSEWHERE, T0) is None
    out_of_range = dataclasses.replace(odometry(10**15), agent_id=11)
    assert core.on_datagram(encode(out_of_range, KEY), ELSEWHERE, T0) is None
    heard = core.on_datagram(encode(odometry(101, T0 + 20 * MS), KEY), AGENT, T0 + 20 * MS)
    assert heard is not None, "the real agent's next frame is still accepted"
    assert core.receiver.window.highest() == {(1, FrameType.ODOMETRY): 101}
    assert core.snapshot().codec_drops["too_old"] == 0


def test_a_link_report_claiming_a_huge_round_trip_is_dropped_and_never_published() -> None:
    """F2: the 2^62 ns round trip that stopped a controller never reaches /uav<i>/link."""
    core = ready_core()
    assert core.on_datagram(encode(report(200, 1, 1, round_trip_ns=2**62), KEY), AGENT, T0) is None
    state = core.link_state(1, T0)
    assert state is not None and math.isnan(state.round_trip)
    assert core.snapshot().codec_drops["out_of_bounds"] == 1


def test_a_command_outside_the_wire_bounds_is_not_forwarded() -> None:
    core = ready_core()
    out = core.on_command(1, command(thrust=500.0), T0)
    assert out is CommandDrop.OUT_OF_BOUNDS


def test_the_fleet_failsafe_goes_to_each_agent_on_join_and_once_a_second() -> None:
    """F4: the Fleet's spec.failsafe reaches the robots in authenticated failsafe frames."""
    spec = FailsafeSpec(hold_after=0.4, land_after=2.0, max_command_age=0.25)
    core = ProxyCore(KEY, CoreConfig(fleet="demo", failsafe=spec))
    joined = core.on_datagram(encode(hello(99), KEY), AGENT, T0)
    assert joined is not None and joined.reply is not None
    address, datagram = joined.reply
    frame = Receiver(KEY, expect=frozenset({FrameType.FAILSAFE}), agent_id=1).accept(datagram)
    assert address == AGENT and isinstance(frame, FailsafeFrame)
    assert (frame.hold_after, frame.land_after, frame.max_command_age) == (0.4, 2.0, 0.25)
    soon = core.on_datagram(encode(odometry(100, T0), KEY), AGENT, T0 + 500 * MS)
    assert soon is not None and soon.reply is None
    later = core.on_datagram(encode(odometry(101, T0), KEY), AGENT, T0 + 1000 * MS)
    assert later is not None and later.reply is not None
    assert core.snapshot().stats.failsafe_sent == 2
    assert ProxyCore(KEY).on_datagram(encode(hello(99), KEY), AGENT, T0).reply is None  # type: ignore[union-attr]


COMMAND_KEY = bytes(range(100, 132))


def test_with_a_command_key_only_signed_fresh_commands_are_forwarded() -> None:
    """F3: a DDS participant without the command key cannot pose as the assigned
    controller and generation, nor replay a command it captured."""
    core = ProxyCore(KEY, CoreConfig(fleet="demo", command_key=COMMAND_KEY))
    core.on_datagram(encode(hello(99), KEY), AGENT, T0)
    core.on_datagram(encode(odometry(100), KEY), AGENT, T0 + 3 * MS)
    core.on_assignment(assignment(1, {"cnmpc-1": ([1], 1)}))
    impostor = command()  # the right controller and generation, no key
    assert core.on_command(1, impostor, T0) is CommandDrop.BAD_SIGNATURE
    wrong_key = sign(bytes(range(1, 33)), dataclasses.replace(command(), sequence=7))
    assert core.on_command(1, wrong_key, T0) is CommandDrop.BAD_SIGNATURE
    genuine = sign(COMMAND_KEY, dataclasses.replace(command(), sequence=7))
    assert not isinstance(core.on_command(1, genuine, T0), CommandDrop)
    assert core.on_command(1, genuine, T0) is CommandDrop.REPLAYED
    tampered = dataclasses.replace(genuine, sequence=8, thrust=15.0)  # tag of the old one
    assert core.on_command(1, tampered, T0) is CommandDrop.BAD_SIGNATURE
    newer = sign(COMMAND_KEY, dataclasses.replace(command(), sequence=8))
    assert not isinstance(core.on_command(1, newer, T0), CommandDrop)
    dropped = core.snapshot().stats.dropped
    assert (dropped["bad_signature"], dropped["replayed"]) == (3, 1)


def test_every_field_that_steers_the_agent_is_covered_by_the_command_tag() -> None:
    signed = sign(COMMAND_KEY, dataclasses.replace(command(), sequence=3))
    assert verified(COMMAND_KEY, signed)
    changes = {
        "agent_id": 2,
        "controller_id": "cnmpc-2",
        "generation": 2,
        "sequence": 4,
        "odometry_stamp": Time.from_ns(T0 + 1),
        "roll": 0.2,
        "pitch": 0.2,
        "yaw_rate": 0.1,
        "thrust": 9.0,
    }
    for name, value in changes.items():
        assert not verified(COMMAND_KEY, dataclasses.replace(signed, **{name: value})), name


def test_a_flooding_source_is_rate_limited_before_the_hmac_and_others_still_get_through() -> None:
    """F5: a storm from one address costs a lookup per datagram and starves nobody."""
    core = ready_core()
    forged = encode(odometry(5000), bytes(range(1, 33)))
    for _ in range(1000):
        core.on_datagram(forged, ELSEWHERE, T0 + 10 * MS)
    snapshot = core.snapshot()
    assert snapshot.stats.uplink_drops[UplinkDrop.RATE_LIMITED] == 900
    assert snapshot.codec_drops["bad_tag"] == 100, "only the burst reached the HMAC"
    heard = core.on_datagram(encode(odometry(101, T0), KEY), AGENT, T0 + 10 * MS)
    assert heard is not None, "the real agent's source has its own bucket"
    core.on_datagram(forged, ELSEWHERE, T0 + 1010 * MS)  # one second later: refilled
    assert core.snapshot().codec_drops["bad_tag"] == 101


def test_link_states_are_published_for_reachable_agents_only() -> None:
    core = ready_core()
    core.on_datagram(encode(odometry(1, agent_id=2), KEY), ELSEWHERE, T0)
    core.on_datagram(encode(hello(2, HelloState.LEAVE, agent_id=2), KEY), ELSEWHERE, T0)
    assert core.agent_ids() == [1, 2]
    assert core.link_state(2, T0) is None, "agent 2 left"
    state = core.link_state(1, T0 + 1000 * MS)
    assert state is not None and state.agent_id == 1
    assert state.header.stamp == Time.from_ns(T0 + 1000 * MS)
    assert state.uplink_delay == pytest.approx(0.003)
    assert math.isnan(state.round_trip) and math.isnan(state.loss_down)
    assert (state.packets_up, state.packets_down, state.loss_up) == (2, 0, 0.0)

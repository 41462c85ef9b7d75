"""The node's inputs are bounded and its readiness follows its solutions (issue 13, F2).

The ROS side is the in-process loopback transport (no DDS); the controller is the real one.
"""

from __future__ import annotations

import pytest

from cnmpc_fleet.command_auth import verified
from cnmpc_fleet.ros.fleet_msgs import AttitudeThrustCommand, LinkState
from cnmpc_fleet.ros.msgs import (
    Header,
    MultiDOFJointTrajectory,
    Odometry,
    Point,
    Pose,
    PoseWithCovariance,
    Quaternion,
)
from cnmpc_fleet.spec.model import NmpcSpec
from cnmpc_node.controller import CnmpcController
from cnmpc_node.node import READY_LOST_AFTER, CnmpcNode, NodeIdentity
from cnmpc_node.predictor import MAX_DELAY
from cnmpc_node.ros_messages import time_from_seconds
from cnmpc_node.validation import Rejection
from udp_proxy.loopback_transport import LoopbackTransport

AGENT = 3
T0 = 1_700_000_000.0


class SteppedClock:
    def __init__(self) -> None:
        self.now = T0

    def __call__(self) -> float:
        return self.now


def odometry(stamp: float) -> Odometry:
    return Odometry(
        header=Header(stamp=time_from_seconds(stamp), frame_id="world"),
        child_frame_id=f"uav{AGENT}/base_link",
        pose=PoseWithCovariance(
            pose=Pose(position=Point(0.0, 0.0, 1.0), orientation=Quaternion(0.0, 0.0, 0.0, 1.0))
        ),
    )


def test_an_absurd_round_trip_is_refused_and_readyz_follows_the_solutions() -> None:
    transport = LoopbackTransport()
    clock = SteppedClock()
    spec = NmpcSpec(horizon=10)
    node = CnmpcNode(
        NodeIdentity("cnmpc-1", (AGENT,), 1), transport, CnmpcController(spec, (AGENT,)), clock
    )
    node.start()
    commands: list[AttitudeThrustCommand] = []
    transport.subscribe(f"/uav{AGENT}/command", AttitudeThrustCommand, commands.append)
    odometry_topic = transport.publisher(f"/uav{AGENT}/odometry", Odometry)
    link_topic = transport.publisher(f"/uav{AGENT}/link", LinkState)

    for _ in range(3):
        clock.now += spec.sampling_time
        odometry_topic.publish(odometry(clock.now))
        node.tick()
    assert node.ready

    link_topic.publish(LinkState(agent_id=AGENT, round_trip=2**62 * 1e-9))
    link_topic.publish(LinkState(agent_id=AGENT, round_trip=float("inf")))
    clock.now += spec.sampling_time
    odometry_topic.publish(odometry(clock.now))
    node.tick()
    assert node.controller.delay <= MAX_DELAY
    assert node.controller.stats.rejected["out_of_bounds"] == 2
    assert node.ready and len(commands) == 4

    for step in range(READY_LOST_AFTER):
        assert node.ready, f"still ready after {step} steps without a valid solution"
        clock.now += 1.0  # no odometry: every step is stale, no solve
        node.tick()
    assert not node.ready, "/readyz turns false without valid solutions"
    clock.now += spec.sampling_time
    odometry_topic.publish(odometry(clock.now))
    node.tick()
    assert node.ready


def test_the_node_signs_every_command_with_the_command_key() -> None:
    """F3: the controller's half of command authentication."""
    key = bytes(range(50, 82))
    transport = LoopbackTransport()
    clock = SteppedClock()
    spec = NmpcSpec(horizon=10)
    node = CnmpcNode(
        NodeIdentity("cnmpc-1", (AGENT,), 1),
        transport,
        CnmpcController(spec, (AGENT,)),
        clock,
        command_key=key,
    )
    node.start()
    commands: list[AttitudeThrustCommand] = []
    transport.subscribe(f"/uav{AGENT}/command", AttitudeThrustCommand, commands.append)
    odometry_topic = transport.publisher(f"/uav{AGENT}/odometry", Odometry)
    for _ in range(3):
        clock.now += spec.sampling_time
        odometry_topic.publish(odometry(clock.now))
        node.tick()
    assert len(commands) == 3 and all(verified(key, c) for c in commands)
    sequences = [c.sequence for c in commands]
    assert sequences == sorted(set(sequences)) and sequences[0] > 10**15, "from the clock"


def test_a_late_safe_node_sends_the_flown_plan_at_every_tick_while_a_solve_stalls() -> None:
    """`fleet cnmpc`'s mode: the solve runs in a worker, so a solve stalled for a second
    does not stop the commands; they continue the plan the agent flies (generous bounds:
    this is behaviour, not speed)."""
    import threading
    import time

    import numpy as np

    transport = LoopbackTransport()
    spec = NmpcSpec(horizon=10, time_budget=0.09)
    controller = CnmpcController(spec, (AGENT,), late_safe=True)
    node = CnmpcNode(NodeIdentity("cnmpc-1", (AGENT,), 1), transport, controller)
    node.start()
    arrivals: list[tuple[float, AttitudeThrustCommand]] = []
    transport.subscribe(
        f"/uav{AGENT}/command",
        AttitudeThrustCommand,
        lambda msg: arrivals.append((time.monotonic(), msg)),
    )
    odometry_topic = transport.publisher(f"/uav{AGENT}/odometry", Odometry)
    odometry_topic.publish(odometry(time.time()))
    node.drain()
    controller.update_reference(AGENT, [2.0, 0.0, 1.0])
    stalled: list[tuple[float, float]] = []
    solve = controller.solve

    def slow_solve(request):  # type: ignore[no-untyped-def]
        if len(stalled) == 0 and controller.stats.snapshot().solves == 3:
            began = time.monotonic()
            time.sleep(1.0)
            stalled.append((began, time.monotonic()))
        return solve(request)

    controller.solve = slow_solve  # type: ignore[method-assign]
    stop = threading.Event()

    def feed() -> None:
        while not stop.wait(0.02):
            odometry_topic.publish(odometry(time.time()))

    feeder = threading.Thread(target=feed, daemon=True)
    feeder.start()
    loop = threading.Thread(target=node.run, daemon=True)
    loop.start()
    deadline = time.monotonic() + 60
    while (not stalled or len(arrivals) < 25) and time.monotonic() < deadline:
        time.sleep(0.05)
    node.stop()
    stop.set()
    loop.join(timeout=30)
    assert stalled, "the stalled solve ran"
    began, ended = stalled[0]
    during = [msg for t, msg in arrivals if began + 0.15 < t < ended]
    assert len(during) >= 3, f"{len(during)} commands during a 1 s stall"
    assert controller.late_ticks >= 3
    pitches = {round(msg.pitch, 9) for msg in during}
    assert len(pitches) > 1, "the flown plan's successive inputs, not one held command"
    assert all(np.isfinite(msg.thrust) for _, msg in arrivals)


def test_on_the_wall_clock_the_inputs_wait_until_a_tick_takes_them() -> None:
    """The agents' odometry, reference and link state are polled subscriptions: nothing
    reaches the controller on arrival (no executor callback per 50 Hz sample); the next tick
    takes everything received since the last one, in order, so the newest odometry counts and
    a bad sample among them is still refused and counted."""
    transport = LoopbackTransport()
    clock = SteppedClock()
    spec = NmpcSpec(horizon=10)
    controller = CnmpcController(spec, (AGENT,))
    node = CnmpcNode(NodeIdentity("cnmpc-1", (AGENT,), 1), transport, controller, clock)
    node.start()
    odometry_topic = transport.publisher(f"/uav{AGENT}/odometry", Odometry)
    link_topic = transport.publisher(f"/uav{AGENT}/link", LinkState)
    reference_topic = transport.publisher(f"/uav{AGENT}/reference", MultiDOFJointTrajectory)
    assert odometry_topic.subscription_count() == 1
    for k in (1, 2, 3):
        odometry_topic.publish(odometry(T0 + 0.02 * k))
    bad = odometry(T0 + 0.07)
    bad.pose.pose.position.z = float("nan")
    odometry_topic.publish(bad)
    link_topic.publish(LinkState(agent_id=AGENT, round_trip=0.04))
    assert reference_topic.subscription_count() == 1
    assert controller.odometry_stamps() == [float("-inf")], "nothing taken before a tick"
    assert node.inbox == type(node.inbox)()
    clock.now = T0 + 0.1
    node.tick()
    assert controller.odometry_stamps() == [T0 + 0.06]
    assert controller.stats.snapshot().rejected == {Rejection.NON_FINITE: 1}
    assert controller.delay == 0.04


def test_a_quiet_node_publishes_and_turns_ready_only_after_its_quiet_valid_ticks() -> None:
    """`fleet cnmpc` solves its first ticks without publishing: the proxy hands agents over
    on the new owner's first command, so the old controller flies them through the new
    one's start transient. Ticks without a valid solution (no odometry yet) do not count."""
    transport = LoopbackTransport()
    clock = SteppedClock()
    spec = NmpcSpec(horizon=10)
    node = CnmpcNode(
        NodeIdentity("cnmpc-1", (AGENT,), 1),
        transport,
        CnmpcController(spec, (AGENT,)),
        clock,
        quiet_ticks=3,
    )
    node.start()
    commands: list[AttitudeThrustCommand] = []
    transport.subscribe(f"/uav{AGENT}/command", AttitudeThrustCommand, commands.append)
    odometry_topic = transport.publisher(f"/uav{AGENT}/odometry", Odometry)
    clock.now += spec.sampling_time
    node.tick()  # no odometry: no valid solution, not counted
    for _ in range(3):
        clock.now += spec.sampling_time
        odometry_topic.publish(odometry(clock.now))
        node.tick()
        assert commands == [] and not node.ready
    clock.now += spec.sampling_time
    odometry_topic.publish(odometry(clock.now))
    node.tick()
    assert len(commands) == 1 and node.ready
    with pytest.raises(ValueError, match="quiet_ticks"):
        CnmpcNode(NodeIdentity("cnmpc-1", (AGENT,), 1), transport, node.controller, quiet_ticks=-1)

"""The node's inputs are bounded and its readiness follows its solutions (issue 13, F2).

The ROS side is the in-process loopback transport (no DDS); the controller is the real one.
"""

from __future__ import annotations

from cnmpc_fleet.command_auth import verified
from cnmpc_fleet.ros.fleet_msgs import AttitudeThrustCommand, LinkState
from cnmpc_fleet.ros.msgs import Header, Odometry, Point, Pose, PoseWithCovariance, Quaternion
from cnmpc_fleet.spec.model import NmpcSpec
from cnmpc_node.controller import CnmpcController
from cnmpc_node.node import READY_LOST_AFTER, CnmpcNode, NodeIdentity
from cnmpc_node.predictor import MAX_DELAY
from cnmpc_node.ros_messages import time_from_seconds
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

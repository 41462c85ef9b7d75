"""`fleet cnmpc --use-sim-time`: the node steps on its agents' odometry, not on the wall clock.

The ROS side is the in-process loopback transport; the controller is the real one. The
odometry is stamped with a simulation's clock that starts at 0 and moves only when the
test says so, as a stepped simulation's does.
"""

from __future__ import annotations

import threading
import time

from cnmpc_fleet.contracts import cnmpc_argv
from cnmpc_fleet.ros.fleet_msgs import AttitudeThrustCommand, LinkState
from cnmpc_fleet.ros.msgs import Header, Odometry, Point, Pose, PoseWithCovariance, Quaternion
from cnmpc_fleet.spec.model import NmpcSpec
from cnmpc_node.controller import CnmpcController
from cnmpc_node.node import CnmpcNode, NodeIdentity
from cnmpc_node.ros_messages import time_from_seconds
from cnmpc_node.sim_clock import due_tick, reached_tick
from udp_proxy.loopback_transport import LoopbackTransport

AGENTS = (3, 4)
ODOMETRY_PERIOD = 0.02


def odometry(agent: int, stamp: float) -> Odometry:
    return Odometry(
        header=Header(stamp=time_from_seconds(stamp), frame_id="world"),
        child_frame_id=f"uav{agent}/base_link",
        pose=PoseWithCovariance(
            pose=Pose(
                position=Point(2.0 * agent, 0.0, 1.0), orientation=Quaternion(0.0, 0.0, 0.0, 1.0)
            )
        ),
    )


def test_a_tick_is_due_once_every_agent_reached_it() -> None:
    assert reached_tick([float("-inf"), 0.3], 0.1) is None
    assert reached_tick([0.29999999999, 0.34], 0.1) == 3, "a sum of physics steps still counts"
    assert reached_tick([0.38, 0.2], 0.1) == 2
    assert due_tick([0.3, 0.3], 0.1, None) == 3
    assert due_tick([0.32, 0.38], 0.1, 3) is None
    assert due_tick([0.4, 0.42], 0.1, 3) == 4


def test_the_node_steps_once_per_tick_of_the_odometry_whatever_the_wall_clock_does() -> None:
    """As `fleet cnmpc --use-sim-time` builds it: late-safe, solving on the control thread
    right after it sent a tick's commands (the simulation waits for those, not the solve)."""
    transport = LoopbackTransport()
    spec = NmpcSpec(horizon=10)
    controller = CnmpcController(spec, AGENTS, late_safe=True, wall_budget=False)
    assert controller.solver.time_budget is None
    node = CnmpcNode(NodeIdentity("cnmpc-1", AGENTS, 1), transport, controller, use_sim_time=True)
    node.start()
    commands: list[AttitudeThrustCommand] = []
    for agent in AGENTS:
        transport.subscribe(f"/uav{agent}/command", AttitudeThrustCommand, commands.append)
    odometry_of = {a: transport.publisher(f"/uav{a}/odometry", Odometry) for a in AGENTS}
    link = transport.publisher(f"/uav{AGENTS[0]}/link", LinkState)
    loop = threading.Thread(target=node.run, daemon=True)
    loop.start()

    def publish(agents: tuple[int, ...], stamp: float) -> None:
        for agent in agents:
            odometry_of[agent].publish(odometry(agent, stamp))

    def wait_for(count: int) -> None:
        deadline = time.monotonic() + 60.0
        while len(commands) < count and time.monotonic() < deadline:
            time.sleep(0.01)
        time.sleep(0.2)  # and nothing more comes

    try:
        link.publish(LinkState(agent_id=AGENTS[0], round_trip=0.3))
        publish(AGENTS, 0.0)
        time.sleep(0.5)
        assert commands == [], "late-safe: the answer made at tick 0 is for tick 1"
        for k in range(1, 5):  # off-grid odometry: no step
            publish(AGENTS, k * ODOMETRY_PERIOD)
        publish((3,), 0.1)  # agent 4 has not reached tick 1 yet
        time.sleep(0.5)
        assert commands == []
        publish((4,), 0.1)
        wait_for(2)
        assert sorted(c.agent_id for c in commands) == [3, 4], "one command per agent"
        publish(AGENTS, 0.2)
        wait_for(4)
        assert len(commands) == 4
        stamps = [c.odometry_stamp.sec + c.odometry_stamp.nanosec * 1e-9 for c in commands]
        assert stamps == [0.1, 0.1, 0.2, 0.2], "each command answers its tick's odometry"
        assert [c.header.stamp.sec for c in commands] == [0, 0, 0, 0], "stamped on sim time"
    finally:
        node.stop()
        loop.join(timeout=10)
    assert not loop.is_alive()
    assert controller.delay == 0.0, "no delay compensation: a stepped sim has none"
    assert controller.stats.deadline_misses == 0 and controller.late_ticks == 0


def test_the_demo_asks_a_controller_for_sim_time_with_one_flag() -> None:
    argv = cnmpc_argv("cnmpc-1", (1, 2), 3, NmpcSpec(), "127.0.0.1:0", use_sim_time=True)
    assert argv.count("--use-sim-time") == 1
    assert "--use-sim-time" not in cnmpc_argv("cnmpc-1", (1, 2), 3, NmpcSpec(), "127.0.0.1:0")

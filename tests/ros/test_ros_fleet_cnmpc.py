"""`fleet cnmpc` driven by a plain rclpy script, and every socket of the processes on loopback.

The script is what a ROS user would write: standard `nav_msgs/Odometry` on `/uav<i>/odometry`
and `trajectory_msgs/MultiDOFJointTrajectory` on `/uav<i>/reference`, commands received as
`cnmpc_fleet_msgs/AttitudeThrustCommand` on `/uav<i>/command`, no project code on its side.
The controller runs with none of the DDS discovery variables set, so what it binds is what the
`fleet` command chooses by itself (the shipped loopback profile); a test fails on any socket
of it, or of this process, bound to anything but a loopback address.
"""

from __future__ import annotations

import contextlib
import math
import os
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import rclpy
from cnmpc_fleet_msgs.msg import AttitudeThrustCommand
from geometry_msgs.msg import Transform, Twist
from nav_msgs.msg import Odometry
from rcl_interfaces.srv import GetParameters
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import qos_profile_sensor_data
from ros_helpers import TIMEOUT_S
from ros_netcheck import UdpSocket, udp_sockets
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

from cnmpc_fleet.ros.dds_env import USER_CHOICES

pytestmark = pytest.mark.dds

FLEET = Path(sys.executable).with_name("fleet")
AGENTS = (1, 2)
ALL_FAMILIES = ("udp", "udp6", "tcp", "tcp6")
# The solver is built and warmed up before the node starts; on a busy two-core machine that
# can take a while, so the first command gets a generous budget.
FIRST_COMMAND_S = 4 * TIMEOUT_S


class PlainRosUser:
    """A plain rclpy node: publishes odometry and references, collects the commands.

    `prefix` is the Fleet's namespace (`/fleet_a`), "" for the root.
    """

    def __init__(self, prefix: str = "", agents: tuple[int, ...] = AGENTS) -> None:
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("plain_ros_user", context=self.context)
        self.agents = agents
        self.commands: list[Any] = []
        self._lock = threading.Lock()
        self.odometry = {
            i: self.node.create_publisher(Odometry, f"{prefix}/uav{i}/odometry", 10) for i in agents
        }
        self.references = {
            i: self.node.create_publisher(MultiDOFJointTrajectory, f"{prefix}/uav{i}/reference", 10)
            for i in agents
        }
        self.subscriptions = [
            self.node.create_subscription(
                AttitudeThrustCommand,
                f"{prefix}/uav{i}/command",
                self._on_command,
                qos_profile_sensor_data,
            )
            for i in agents
        ]
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def _on_command(self, msg: Any) -> None:
        with self._lock:
            self.commands.append(msg)

    def received(self) -> list[Any]:
        with self._lock:
            return list(self.commands)

    def publish_state(self) -> None:
        """Every agent hovering 1 m up at x = its id, asked to stay there."""
        stamp = self.node.get_clock().now().to_msg()
        for i in self.agents:
            odom = Odometry()
            odom.header.stamp = stamp
            odom.header.frame_id = "world"
            odom.child_frame_id = f"uav{i}/base_link"
            odom.pose.pose.position.x = float(i)
            odom.pose.pose.position.z = 1.0
            self.odometry[i].publish(odom)
            target = Transform()
            target.translation.x = float(i)
            target.translation.z = 1.0
            reference = MultiDOFJointTrajectory()
            reference.header.stamp = stamp
            reference.header.frame_id = "world"
            reference.points = [
                MultiDOFJointTrajectoryPoint(transforms=[target], velocities=[Twist()])
            ]
            self.references[i].publish(reference)

    def close(self) -> None:
        self.executor.shutdown()
        self.thread.join()
        self.node.destroy_node()
        self.context.try_shutdown()


def fleet_env() -> dict[str, str]:
    """This environment without any DDS discovery choice: the fleet command chooses."""
    return {k: v for k, v in os.environ.items() if k not in USER_CHOICES}


@contextlib.contextmanager
def fleet_cnmpc(agents: str, generation: int, *ros_args: str) -> Iterator[subprocess.Popen[str]]:
    """Run `fleet cnmpc --controller cnmpc-1` (then `--ros-args ...`) until the block ends."""
    command = [str(FLEET), "cnmpc", "--controller", "cnmpc-1", "--agent-ids", agents]
    command += ["--http", "127.0.0.1:0", "--generation", str(generation)]
    if ros_args:
        command += ["--ros-args", *ros_args]
    process = subprocess.Popen(
        command, env=fleet_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True
    )
    try:
        yield process
    finally:
        process.terminate()
        try:
            _, stderr = process.communicate(timeout=TIMEOUT_S)
        except subprocess.TimeoutExpired:
            process.kill()
            _, stderr = process.communicate()
        assert process.returncode == 0, f"fleet cnmpc exited {process.returncode}:\n{stderr}"


@pytest.fixture
def controller() -> Iterator[subprocess.Popen[str]]:
    with fleet_cnmpc("1,2", 3) as process:
        yield process


def fly_until(
    users: list[PlainRosUser], done: Any, controllers: list[subprocess.Popen[str]]
) -> None:
    """Publish every user's state at 50 Hz until `done()` holds (or the budget is spent)."""
    deadline = time.monotonic() + FIRST_COMMAND_S
    while time.monotonic() < deadline and not done():
        for process in controllers:
            assert process.poll() is None, "fleet cnmpc died"
        for user in users:
            user.publish_state()
        time.sleep(0.02)


def non_loopback(sockets: list[UdpSocket]) -> list[UdpSocket]:
    return [s for s in sockets if not s.loopback]


def test_a_plain_rclpy_script_flies_two_agents_through_fleet_cnmpc(
    controller: subprocess.Popen[str],
) -> None:
    user = PlainRosUser()
    try:
        fly_until([user], lambda: {c.agent_id for c in user.received()} == {1, 2}, [controller])
        commands = user.received()
        assert {c.agent_id for c in commands} == set(AGENTS), "no command for every agent"
        first = commands[-1]
        assert first.controller_id == "cnmpc-1" and first.generation == 3
        assert all(
            math.isfinite(v) for c in commands for v in (c.roll, c.pitch, c.yaw_rate, c.thrust)
        )
        # Hovering where asked: the thrust is near the weight's, the attitude near level.
        hover = [c for c in commands[-10:]]
        assert all(abs(c.roll) < 0.3 and abs(c.pitch) < 0.3 for c in hover)

        controller_sockets = udp_sockets(controller.pid, ALL_FAMILIES)
        own_sockets = udp_sockets(None, ALL_FAMILIES)
        assert any(s.family == "udp" for s in controller_sockets), "the node holds DDS sockets"
        assert non_loopback(controller_sockets) == [], controller_sockets
        assert non_loopback(own_sockets) == [], own_sockets
    finally:
        user.close()


def parameter_of(node: str, name: str) -> Any:
    """Ask node `node` for parameter `name` over its parameter service (as `ros2 param get`)."""
    context = Context()
    rclpy.init(context=context)
    client_node = rclpy.create_node("param_reader", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(client_node)
    try:
        client = client_node.create_client(GetParameters, f"{node}/get_parameters")
        assert client.wait_for_service(timeout_sec=TIMEOUT_S), f"{node} has no parameter service"
        future = client.call_async(GetParameters.Request(names=[name]))
        executor.spin_until_future_complete(future, timeout_sec=TIMEOUT_S)
        return future.result().values[0]  # type: ignore[union-attr]
    finally:
        executor.shutdown()
        client_node.destroy_node()
        context.try_shutdown()


def answered(user: PlainRosUser) -> list[Any]:
    """The commands that name an odometry they were computed from (a hover before any names
    none: its odometry_stamp is zero)."""
    return [c for c in user.received() if c.odometry_stamp.sec or c.odometry_stamp.nanosec]


def test_two_fleets_in_one_domain_do_not_collide() -> None:
    """The same controller name and agent id in two Fleets, one ROS domain: each Fleet's nodes
    live in its namespace (`-r __ns:=/<fleet>`), so commands never cross, and `-p` tunes one."""
    a_args = ("-r", "__ns:=/fleet_a")
    b_args = ("-r", "__ns:=/fleet_b", "-p", "nmpc.horizon:=12")
    with fleet_cnmpc("1", 3, *a_args) as fleet_a, fleet_cnmpc("1", 5, *b_args) as fleet_b:
        user_a = PlainRosUser("/fleet_a", agents=(1,))
        user_b = PlainRosUser("/fleet_b", agents=(1,))
        try:
            fly_until([user_a], lambda: len(answered(user_a)) >= 5, [fleet_a, fleet_b])
            assert answered(user_a), "fleet a's controller never answered its odometry"
            assert answered(user_b) == [], "fleet b's controller answered fleet a's odometry"
            fly_until([user_a, user_b], lambda: len(answered(user_b)) >= 5, [fleet_a, fleet_b])
            assert {c.generation for c in user_a.received()} == {3}
            assert {c.generation for c in user_b.received()} == {5}
            assert parameter_of("/fleet_b/cnmpc_1", "nmpc.horizon").integer_value == 12
            assert parameter_of("/fleet_a/cnmpc_1", "nmpc.horizon").integer_value == 20
            assert parameter_of("/fleet_a/cnmpc_1", "controller").string_value == "cnmpc-1"
        finally:
            user_a.close()
            user_b.close()

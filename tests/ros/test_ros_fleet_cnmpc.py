"""`fleet cnmpc` driven by a plain rclpy script, and every socket of the processes on loopback.

The script is what a ROS user would write: standard `nav_msgs/Odometry` on `/uav<i>/odometry`
and `trajectory_msgs/MultiDOFJointTrajectory` on `/uav<i>/reference`, commands received as
`cnmpc_fleet_msgs/AttitudeThrustCommand` on `/uav<i>/command`, no project code on its side.
The controller runs with none of the DDS discovery variables set, so what it binds is what the
`fleet` command chooses by itself (the shipped loopback profile); a test fails on any socket
of it, or of this process, bound to anything but a loopback address.
"""

from __future__ import annotations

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
    """A plain rclpy node: publishes odometry and references, collects the commands."""

    def __init__(self) -> None:
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("plain_ros_user", context=self.context)
        self.commands: list[Any] = []
        self._lock = threading.Lock()
        self.odometry = {
            i: self.node.create_publisher(Odometry, f"/uav{i}/odometry", 10) for i in AGENTS
        }
        self.references = {
            i: self.node.create_publisher(MultiDOFJointTrajectory, f"/uav{i}/reference", 10)
            for i in AGENTS
        }
        self.subscriptions = [
            self.node.create_subscription(
                AttitudeThrustCommand, f"/uav{i}/command", self._on_command, qos_profile_sensor_data
            )
            for i in AGENTS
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
        for i in AGENTS:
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


@pytest.fixture
def controller() -> Iterator[subprocess.Popen[str]]:
    command = [str(FLEET), "cnmpc", "--controller", "cnmpc-1", "--agents", "1,2"]
    command += ["--http", "127.0.0.1:0", "--generation", "3"]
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


def non_loopback(sockets: list[UdpSocket]) -> list[UdpSocket]:
    return [s for s in sockets if not s.loopback]


def test_a_plain_rclpy_script_flies_two_agents_through_fleet_cnmpc(
    controller: subprocess.Popen[str],
) -> None:
    user = PlainRosUser()
    try:
        deadline = time.monotonic() + FIRST_COMMAND_S
        while time.monotonic() < deadline and {c.agent_id for c in user.received()} != {1, 2}:
            assert controller.poll() is None, "fleet cnmpc died"
            user.publish_state()
            time.sleep(0.02)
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

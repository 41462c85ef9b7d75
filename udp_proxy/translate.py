"""Translate between wire frames and ROS messages (pure).

Odometry follows nav_msgs conventions: the pose in ``header.frame_id`` (``world``, ENU), the
twist in ``child_frame_id`` (``uav<i>/base_link``, FLU), so the world-frame velocity of the
frame is rotated into the body; covariances are left zero, which ROS reads as unknown.
``header.stamp`` is the agent's send time of the frame: a command names the odometry it
was computed from by that stamp (``odometry_stamp``), and the proxy answers with the
frame's sequence and times echoed.
"""

from __future__ import annotations

import math

from cnmpc_fleet.contracts import split_instance
from cnmpc_fleet.ros.fleet_msgs import AttitudeThrustCommand, LinkState
from cnmpc_fleet.ros.msgs import (
    Header,
    Odometry,
    Point,
    Pose,
    PoseWithCovariance,
    Quaternion,
    Time,
    Twist,
    TwistWithCovariance,
    Vector3,
)
from cnmpc_fleet.ros.odometry import rotate
from udp_proxy.link_state import LinkEstimate, OdometryRecord
from udp_proxy.wire import CommandFrame, OdometryFrame, bounds
from udp_proxy.wire.frames import CONTROLLER_ID_SIZE

WORLD_FRAME = "world"


def child_frame(agent_id: int) -> str:
    """Return the body frame of agent ``agent_id``, as the simulator's ``uav{i}/`` prefix."""
    return f"uav{agent_id}/base_link"


def odometry_message(frame: OdometryFrame) -> Odometry:
    """Return the nav_msgs/Odometry of one odometry frame."""
    px, py, pz = frame.position
    w, x, y, z = frame.orientation
    vx, vy, vz = rotate(frame.orientation, frame.velocity, inverse=True)
    wx, wy, wz = frame.angular_velocity
    return Odometry(
        header=Header(stamp=Time.from_ns(frame.sent_ns), frame_id=WORLD_FRAME),
        child_frame_id=child_frame(frame.agent_id),
        pose=PoseWithCovariance(pose=Pose(Point(px, py, pz), Quaternion(x, y, z, w))),
        twist=TwistWithCovariance(twist=Twist(Vector3(vx, vy, vz), Vector3(wx, wy, wz))),
    )


def finite(msg: AttitudeThrustCommand) -> bool:
    """Return whether every set-point of a command is a finite number."""
    return all(map(math.isfinite, (msg.roll, msg.pitch, msg.yaw_rate, msg.thrust)))


def command_within(msg: AttitudeThrustCommand) -> bool:
    """Return whether a (finite) command's set-points and generation fit the wire's bounds."""
    return (
        abs(msg.roll) <= bounds.MAX_TILT
        and abs(msg.pitch) <= bounds.MAX_TILT
        and abs(msg.yaw_rate) <= bounds.MAX_YAW_RATE
        and 0.0 <= msg.thrust <= bounds.MAX_THRUST
        and 0 <= msg.generation <= bounds.MAX_GENERATION
    )


def wire_controller_id(controller_id: str) -> bool:
    """Return whether a controller id fits the wire's field (32 UTF-8 bytes, no NUL)."""
    try:
        raw = controller_id.encode("utf-8")
    except UnicodeEncodeError:
        return False
    return len(raw) <= CONTROLLER_ID_SIZE and b"\0" not in raw


def command_frame(
    msg: AttitudeThrustCommand,
    agent_id: int,
    sequence: int,
    sent_ns: int,
    odometry: OdometryRecord,
) -> CommandFrame:
    """Return the command frame of a (checked) command answering ``odometry``."""
    return CommandFrame(
        agent_id,
        sequence,
        sent_ns,
        msg.roll,
        msg.pitch,
        msg.yaw_rate,
        msg.thrust,
        odometry.sequence,
        odometry.sent_ns,
        odometry.received_ns,
        msg.generation,
        split_instance(msg.controller_id)[0],
    )


def link_state_message(estimate: LinkEstimate, now_ns: int) -> LinkState:
    """Return the LinkState of one agent's estimates, stamped ``now_ns`` (proxy clock)."""
    return LinkState(
        header=Header(stamp=Time.from_ns(now_ns), frame_id=""),
        agent_id=estimate.agent_id,
        uplink_delay=estimate.uplink_delay,
        downlink_delay=estimate.downlink_delay,
        round_trip=estimate.round_trip,
        loss_up=estimate.loss_up,
        loss_down=estimate.loss_down,
        packets_up=estimate.packets_up,
        packets_down=estimate.packets_down,
    )

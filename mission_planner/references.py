"""Reference messages: a target point as the one-point trajectory the CNMPC reads. Pure."""

from __future__ import annotations

from cnmpc_fleet.ros.msgs import (
    Header,
    MultiDOFJointTrajectory,
    MultiDOFJointTrajectoryPoint,
    Time,
    Transform,
    Twist,
    Vector3,
)
from mission_planner.formation import Point


def reference_message(agent_id: int, target: Point, stamp_ns: int) -> MultiDOFJointTrajectory:
    """Return ``/uav<i>/reference``: one point at ``target`` (world, ENU) with zero velocity."""
    x, y, z = target
    point = MultiDOFJointTrajectoryPoint(
        transforms=[Transform(translation=Vector3(x, y, z))],
        velocities=[Twist()],
    )
    return MultiDOFJointTrajectory(
        header=Header(stamp=Time.from_ns(stamp_ns), frame_id="world"),
        joint_names=[f"uav{agent_id}"],
        points=[point],
    )

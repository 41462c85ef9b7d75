"""Build fully populated sample messages, every field distinct from its default."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from cnmpc_fleet.ros import fleet_msgs as fm
from cnmpc_fleet.ros import msgs as m


def header(frame: str = "world", sec: int = 1_700_000_000, nanosec: int = 123_456_789) -> m.Header:
    return m.Header(stamp=m.Time(sec=sec, nanosec=nanosec), frame_id=frame)


def odometry(agent: int = 7, x: float = 1.25) -> m.Odometry:
    return m.Odometry(
        header=header(),
        child_frame_id=f"uav{agent}/base_link",
        pose=m.PoseWithCovariance(
            pose=m.Pose(
                position=m.Point(x=x, y=-2.5, z=10.0),
                orientation=m.Quaternion(x=0.1, y=-0.2, z=0.3, w=0.927),
            ),
            covariance=[0.01 * (i + 1) for i in range(36)],
        ),
        twist=m.TwistWithCovariance(
            twist=m.Twist(
                linear=m.Vector3(x=0.5, y=0.25, z=-0.125),
                angular=m.Vector3(x=-0.01, y=0.02, z=0.03),
            ),
            covariance=[-1.0 * i for i in range(36)],
        ),
    )


def trajectory() -> m.MultiDOFJointTrajectory:
    points = [
        m.MultiDOFJointTrajectoryPoint(
            transforms=[
                m.Transform(
                    translation=m.Vector3(x=float(k), y=2.0 * k, z=5.0),
                    rotation=m.Quaternion(x=0.0, y=0.0, z=0.38268343, w=0.92387953),
                )
            ],
            velocities=[m.Twist(linear=m.Vector3(x=1.0), angular=m.Vector3(z=0.1 * k))],
            accelerations=[m.Twist(linear=m.Vector3(y=-0.5))] if k % 2 else [],
            time_from_start=m.Duration(sec=k, nanosec=500_000_000),
        )
        for k in range(3)
    ]
    return m.MultiDOFJointTrajectory(header=header(), joint_names=["uav7"], points=points)


def command() -> fm.AttitudeThrustCommand:
    return fm.AttitudeThrustCommand(
        header=header("uav7/base_link", nanosec=5),
        agent_id=7,
        controller_id="cnmpc-0",
        generation=2**40 + 3,
        sequence=123_456,
        odometry_stamp=m.Time(sec=1_700_000_000, nanosec=100),
        roll=0.05,
        pitch=-0.04,
        yaw_rate=0.3,
        thrust=9.81,
    )


def assignment() -> fm.Assignment:
    return fm.Assignment(
        generation=17,
        fleet="demo",
        controllers=[
            fm.ControllerAssignment(name="cnmpc-0", agents=[0, 1, 2]),
            fm.ControllerAssignment(name="cnmpc-1", agents=[3, 4_000_000_000]),
            fm.ControllerAssignment(name="spare", agents=[]),
        ],
    )


def controller_status() -> fm.ControllerStatus:
    return fm.ControllerStatus(
        header=header(),
        controller_id="cnmpc-1",
        generation=17,
        agents=[3, 4],
        ready=True,
        solve_time_median=0.004,
        solve_time_p95=0.009,
        solve_time_max=0.021,
        solves=10_000,
        deadline_misses=3,
        fallbacks=1,
        rejected_inputs=2**63,
        stalled=True,
        no_progress_seconds=7.5,
    )


def link_state() -> fm.LinkState:
    return fm.LinkState(
        header=header(),
        agent_id=4,
        uplink_delay=0.012,
        downlink_delay=0.015,
        round_trip=0.031,
        loss_up=0.01,
        loss_down=0.002,
        packets_up=5000,
        packets_down=4990,
    )


ALL: dict[str, Callable[[], Any]] = {
    "nav_msgs/msg/Odometry": odometry,
    "trajectory_msgs/msg/MultiDOFJointTrajectory": trajectory,
    "std_msgs/msg/String": lambda: m.String(data="hello, fleet"),
    "std_msgs/msg/UInt32": lambda: m.UInt32(data=4_294_967_295),
    "cnmpc_fleet_msgs/msg/AttitudeThrustCommand": command,
    "cnmpc_fleet_msgs/msg/ControllerAssignment": lambda: assignment().controllers[1],
    "cnmpc_fleet_msgs/msg/Assignment": assignment,
    "cnmpc_fleet_msgs/msg/ControllerStatus": controller_status,
    "cnmpc_fleet_msgs/msg/LinkState": link_state,
}

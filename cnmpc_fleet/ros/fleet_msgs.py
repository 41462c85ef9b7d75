"""Define the messages of our own interface package, `cnmpc_fleet_msgs`, as plain dataclasses.

The same layouts ship as a buildable ROS 2 interface package in `interfaces/cnmpc_fleet_msgs/`
for the deployment container; `tests/ros/test_ros_schema.py` fails when the two drift apart.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

from cnmpc_fleet.ros import schema as ros
from cnmpc_fleet.ros.msgs import Header, Time

PACKAGE = "cnmpc_fleet_msgs"


@dataclass(slots=True)
class AttitudeThrustCommand:
    """Carry one attitude/thrust set-point from a cloud controller to one UAV.

    `header.stamp` is when the command was computed and `odometry_stamp` the stamp of the odometry
    it was computed from, so the receiver can measure the whole sense-to-act delay. `generation`
    lets the UAV drop commands from a controller acting under a superseded assignment.
    """

    __ros_type__: ClassVar[str] = f"{PACKAGE}/msg/AttitudeThrustCommand"
    header: Header = field(default_factory=Header)
    agent_id: ros.UInt32 = 0
    controller_id: str = ""
    generation: ros.UInt64 = 0
    sequence: ros.UInt64 = 0
    odometry_stamp: Time = field(default_factory=Time)
    roll: ros.Float64 = 0.0
    pitch: ros.Float64 = 0.0
    yaw_rate: ros.Float64 = 0.0
    thrust: ros.Float64 = 0.0


@dataclass(slots=True)
class ControllerAssignment:
    """Name one controller, the agents (UAV ids) it is responsible for, and its generation.

    `generation` is the fleet generation at which this controller's agent set last changed;
    the proxy forwards an agent's commands only from its owner at that generation or later
    (docs/architecture.md, the assignment protocol).
    """

    __ros_type__: ClassVar[str] = f"{PACKAGE}/msg/ControllerAssignment"
    name: str = ""
    agents: ros.UInt32Seq = field(default_factory=list)
    generation: ros.UInt64 = 0


@dataclass(slots=True)
class Assignment:
    """Publish the partition of a fleet's agents over its controllers (latched).

    `generation` increases with every new partition, so stale controllers can tell they are stale.
    """

    __ros_type__: ClassVar[str] = f"{PACKAGE}/msg/Assignment"
    generation: ros.UInt64 = 0
    fleet: str = ""
    controllers: list[ControllerAssignment] = field(default_factory=list)


@dataclass(slots=True)
class ControllerStatus:
    """Report a controller's health and solver timing (seconds, over a sliding window)."""

    __ros_type__: ClassVar[str] = f"{PACKAGE}/msg/ControllerStatus"
    header: Header = field(default_factory=Header)
    controller_id: str = ""
    generation: ros.UInt64 = 0
    agents: ros.UInt32Seq = field(default_factory=list)
    ready: bool = False
    solve_time_median: ros.Float64 = 0.0
    solve_time_p95: ros.Float64 = 0.0
    solve_time_max: ros.Float64 = 0.0
    solves: ros.UInt64 = 0
    deadline_misses: ros.UInt64 = 0
    fallbacks: ros.UInt64 = 0
    rejected_inputs: ros.UInt64 = 0
    stalled: bool = False
    no_progress_seconds: ros.Float64 = 0.0


@dataclass(slots=True)
class LinkState:
    """Report the measured radio/cloud link of one agent: delays in seconds, losses as fractions."""

    __ros_type__: ClassVar[str] = f"{PACKAGE}/msg/LinkState"
    header: Header = field(default_factory=Header)
    agent_id: ros.UInt32 = 0
    uplink_delay: ros.Float64 = 0.0
    downlink_delay: ros.Float64 = 0.0
    round_trip: ros.Float64 = 0.0
    loss_up: ros.Float64 = 0.0
    loss_down: ros.Float64 = 0.0
    packets_up: ros.UInt64 = 0
    packets_down: ros.UInt64 = 0


ALL: tuple[type, ...] = (
    AttitudeThrustCommand,
    ControllerAssignment,
    Assignment,
    ControllerStatus,
    LinkState,
)

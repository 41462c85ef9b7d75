"""The fleet's ROS 2 topics: their names and the QoS of each side, in one place.

Names are relative, so they resolve in the node's namespace: in the root namespace
`uav7/odometry` is `/uav7/odometry`; a Fleet run under `--ros-args -r __ns:=/fleet_a` (or
`namespace=`) has `/fleet_a/uav7/odometry`, so two Fleets share a ROS domain without meeting.

QoS (docs/architecture.md, "ROS 2 topics"): the 50 Hz streams (odometry, commands) and the 5 Hz
link state are published reliable keep-last 1 — any subscriber, a default-QoS `ros2 topic echo`
included, is matched — and our nodes subscribe to them best-effort (keep-last 5): a lost sample
is not repaired, because the next one supersedes it 20 ms later, and no ACKNACK traffic flows
between our nodes. The assignment and the mission state are latched (reliable, transient-local,
depth 1) so a late joiner gets the one in force. Everything else is ROS's default.
"""

from __future__ import annotations

from cnmpc_fleet.ros.transport import DEFAULT, LATCHED, SENSOR_DATA, Qos

STREAM_PUBLISHER = Qos(depth=1)
"""Reliable keep-last 1: matched by every subscriber; only the newest sample is ever resent."""
STREAM_SUBSCRIBER = SENSOR_DATA
"""Best-effort keep-last 5: no repair of a sample the next one replaces."""

ASSIGNMENT = "fleet/assignment"
CONTROLLER_STATUS = "fleet/controller_status"
MISSION_DESIRED_AGENTS = "fleet/mission/desired_agents"
MISSION_COMMAND = "fleet/mission/command"
MISSION_STATE = "fleet/mission/state"

ASSIGNMENT_QOS = LATCHED
MISSION_STATE_QOS = LATCHED
STATUS_QOS = DEFAULT
REFERENCE_QOS = DEFAULT


def agent_topic(agent: int, leaf: str) -> str:
    """Return `uav<agent>/<leaf>` (relative: resolved in the node's namespace)."""
    return f"uav{agent}/{leaf}"

"""The QoS of each of the fleet's ROS 2 topics (their names are in `cnmpc_fleet.contracts`).

The 50 Hz streams (odometry, commands) and the 5 Hz link state are published reliable
keep-last 1 — any subscriber, a default-QoS `ros2 topic echo` included, is matched — and our
nodes subscribe to them best-effort keep-last 5: a lost sample is not repaired, because the next
one supersedes it 20 ms later, and no ACKNACK traffic flows between our nodes (keep-last 5, not
1: in a migration two controllers publish one agent's commands, and the new owner's first one
must not be overwritten before it is taken). The assignment and the mission state are latched
(reliable, transient-local, depth 1) so a late joiner gets the one in force. Everything else is
ROS's default. docs/architecture.md tables them with the measurement.
"""

from __future__ import annotations

from cnmpc_fleet.ros.transport import DEFAULT, LATCHED, SENSOR_DATA, Qos

STREAM_PUBLISHER = Qos(depth=1)
"""Reliable keep-last 1: matched by every subscriber; only the newest sample is ever resent."""
STREAM_SUBSCRIBER = SENSOR_DATA
"""Best-effort keep-last 5: no repair of a sample the next one replaces."""
ASSIGNMENT_QOS = LATCHED
MISSION_STATE_QOS = LATCHED
STATUS_QOS = DEFAULT
REFERENCE_QOS = DEFAULT

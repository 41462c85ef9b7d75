"""The assignment's new per-controller generation on the DDS wire, decoded by rosbags.

tests/ros checks every message against the shipped .msg files; this pins the field the
assignment protocol added (`ControllerAssignment.generation`) with non-zero values, since
the samples there leave it at its default.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from cnmpc_fleet.ros.cdr import decode, encode
from cnmpc_fleet.ros.fleet_msgs import Assignment, ControllerAssignment

MSG_DIR = Path(__file__).resolve().parents[2] / "cnmpc_fleet/ros/interfaces/cnmpc_fleet_msgs/msg"


def test_controller_generations_cross_the_wire_as_ros_defines_them() -> None:
    store = get_typestore(Stores.ROS2_JAZZY)
    for name in ("ControllerAssignment", "Assignment"):
        text = (MSG_DIR / f"{name}.msg").read_text()
        store.register(get_types_from_msg(text, f"cnmpc_fleet_msgs/msg/{name}"))
    msg = Assignment(
        generation=9,
        fleet="demo",
        controllers=[
            ControllerAssignment("cnmpc-1", [1, 2], 7),
            ControllerAssignment("cnmpc-2", [3], 2**64 - 1),
        ],
    )
    theirs: Any = store.deserialize_cdr(encode(msg), Assignment.__ros_type__)
    assert [(c.name, list(c.agents), c.generation) for c in theirs.controllers] == [
        ("cnmpc-1", [1, 2], 7),
        ("cnmpc-2", [3], 2**64 - 1),
    ]
    assert decode(bytes(store.serialize_cdr(theirs, Assignment.__ros_type__)), Assignment) == msg

"""Node names and namespaces are checked with ROS's rules; a Fleet's namespace is a ROS one."""

from __future__ import annotations

import pytest

from cnmpc_fleet.ros.naming import (
    RosNameError,
    fleet_namespace,
    validate_namespace,
    validate_node_name,
)


def test_node_names() -> None:
    assert validate_node_name("cnmpc_controller_0") == "cnmpc_controller_0"
    for bad in ("0node", "my-node", "ns/node", ""):
        with pytest.raises(RosNameError, match="node name"):
            validate_node_name(bad)


def test_namespaces_are_made_absolute() -> None:
    assert validate_namespace("") == ""
    assert validate_namespace("/") == ""
    assert validate_namespace("fleet_a") == "/fleet_a"
    assert validate_namespace("/site/fleet_a") == "/site/fleet_a"


@pytest.mark.parametrize("bad", ["/a/", "//a", "a b", "/7a", "a-b", "~/x"])
def test_invalid_namespaces_are_refused(bad: str) -> None:
    with pytest.raises(RosNameError, match="invalid ROS namespace"):
        validate_namespace(bad)


def test_fleet_names_map_onto_ros_namespaces() -> None:
    assert fleet_namespace("demo") == "/demo"
    assert fleet_namespace("site-a.fleet") == "/site_a_fleet"
    assert fleet_namespace("7up") == "/f_7up"

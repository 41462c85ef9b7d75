"""Check node names and namespaces with ROS's rules before rcl sees them.

rcl refuses a bad name too, but with an error that names neither the flag nor the rule; these
checks give one line that does. Topic names are resolved by rclpy (relative ones in the node's
namespace, after remapping).
"""

from __future__ import annotations

import re

_TOKEN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


class RosNameError(ValueError):
    """Signal a node name or namespace that ROS would refuse."""


def validate_node_name(name: str) -> str:
    """Return `name` if ROS accepts it as a node name, else raise RosNameError."""
    if not _TOKEN.fullmatch(name):
        raise RosNameError(
            f"invalid ROS node name {name!r}: letters, digits and '_', not starting with a digit"
        )
    return name


def validate_namespace(namespace: str) -> str:
    """Return `namespace` in absolute form (`fleet_a` -> `/fleet_a`; "" stays the root).

    Raises RosNameError for a namespace ROS would refuse.
    """
    if namespace in ("", "/"):
        return ""
    full = namespace if namespace.startswith("/") else f"/{namespace}"
    if not all(_TOKEN.fullmatch(token) for token in full[1:].split("/")):
        raise RosNameError(
            f"invalid ROS namespace {namespace!r}: '/'-separated tokens of letters, digits and "
            "'_', each not starting with a digit, with no empty token or trailing '/'"
        )
    return full


def fleet_namespace(fleet: str) -> str:
    """Return the ROS namespace of a Fleet's nodes: `/<fleet>` with '-' and '.' as '_'.

    Fleet names are Kubernetes names (lowercase letters, digits, '-', '.'); ROS tokens allow
    '_' instead. A name starting with a digit gets a leading 'f_'.
    """
    token = re.sub(r"[^A-Za-z0-9_]", "_", fleet)
    if not token:
        raise RosNameError("a Fleet name is needed for its ROS namespace")
    if token[0].isdigit():
        token = f"f_{token}"
    return validate_namespace(token)

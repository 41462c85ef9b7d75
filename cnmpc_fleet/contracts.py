"""The names the components agree on, said once (docs/architecture.md explains each).

Base layer: every component and the app take these names from here, so a topic, the API
group, a label or the command line of a CNMPC cannot drift apart. The spec package itself
takes the API names from here, so this module imports the spec only inside the functions
that render spec values.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from cnmpc_fleet.spec.model import NmpcSpec

# --- the Fleet resource -------------------------------------------------------------------
API_GROUP = "cnmpc.io"
API_VERSION = "v1alpha1"
KIND = "Fleet"
PLURAL = "fleets"
SINGULAR = "fleet"
SHORT_NAMES = ("flt",)
CRD_NAME = f"{PLURAL}.{API_GROUP}"

# --- labels and annotations ---------------------------------------------------------------
FLEET_LABEL = f"{API_GROUP}/fleet"
"""on every object a Fleet owns: the Fleet's name"""
CONTROLLER_LABEL = f"{API_GROUP}/controller"
"""on a controller's Deployment, Service and pods: ``cnmpc-<k>``"""
AGENTS_ANNOTATION = f"{API_GROUP}/agents"
"""on a controller's Deployment: its agent ids, comma-separated"""
GENERATION_ANNOTATION = f"{API_GROUP}/assignment-generation"
"""on a controller's Deployment: the generation of its agent set"""
MISSION_ANNOTATION = f"{API_GROUP}/mission-state"
"""on the Fleet: the mission planner's phase and anchors (JSON)"""
MANAGED_BY = "cnmpc-fleet-operator"
"""``app.kubernetes.io/managed-by`` of the objects the operator owns"""
PART_OF = "cnmpc-fleet"
"""``app.kubernetes.io/part-of`` of everything the project deploys"""

# --- ROS 2 topics -------------------------------------------------------------------------
# Relative names: resolved in the node's namespace (`/uav3/odometry` in the root namespace,
# `/<fleet>/uav3/odometry` under `--ros-args -r __ns:=/<fleet>`). Their QoS is in
# cnmpc_fleet/ros/topics.py.
ASSIGNMENT_TOPIC = "fleet/assignment"
CONTROLLER_STATUS_TOPIC = "fleet/controller_status"
DESIRED_AGENTS_TOPIC = "fleet/mission/desired_agents"
MISSION_COMMAND_TOPIC = "fleet/mission/command"
MISSION_STATE_TOPIC = "fleet/mission/state"
AGENT_LEAVES = ("odometry", "reference", "command", "link")
"""the per-agent topics, each ``uav<i>/<leaf>``"""


def agent_topic(agent: int, leaf: str) -> str:
    """Return ``uav<agent>/<leaf>`` for one of :data:`AGENT_LEAVES` (relative)."""
    if leaf not in AGENT_LEAVES:
        raise ValueError(f"unknown agent topic {leaf!r}; one of {', '.join(AGENT_LEAVES)}")
    return f"uav{agent}/{leaf}"


# --- hot-standby controller instances -----------------------------------------------------
INSTANCE_SEPARATOR = "#"
"""``controller_id`` of a command from one instance of a replicated controller:
``<controller>#<instance>`` (covered by the command tag); the proxy routes by the part before
it and forwards one instance per agent at a time (docs/architecture.md)."""
INSTANCE_ENV = "FLEET_INSTANCE"
"""the CNMPC's instance id; in a pod, the pod's name (its last dash-separated part is used)"""
MAX_INSTANCE_CHARS = 8


def instance_id(name: str) -> str:
    """Return the instance id of a pod or process ``name``: its last dash-separated part
    (a Deployment pod's random suffix), at most `MAX_INSTANCE_CHARS` characters."""
    tail = name.rsplit("-", 1)[-1]
    return tail[-MAX_INSTANCE_CHARS:]


def instance_controller_id(controller: str, instance: str) -> str:
    """Return the ``controller_id`` one instance puts on its commands (``controller``
    alone without an instance)."""
    return f"{controller}{INSTANCE_SEPARATOR}{instance}" if instance else controller


def split_instance(controller_id: str) -> tuple[str, str]:
    """Return (controller, instance) of a command's ``controller_id`` (instance ``""``)."""
    controller, separator, instance = controller_id.rpartition(INSTANCE_SEPARATOR)
    return (controller, instance) if separator else (controller_id, "")


# --- DDS discovery in a cluster -----------------------------------------------------------
DISCOVERY_PORT = 11811
"""the UDP port of a Fleet's Fast DDS discovery server (Service ``<fleet>-discovery``)"""


def discovery_server(fleet: str, namespace: str, port: int = DISCOVERY_PORT) -> str:
    """Return the ``ROS_DISCOVERY_SERVER`` of a Fleet's pods: its discovery Service."""
    return f"{fleet}-discovery.{namespace}.svc:{port}"


POD_TRANSPORTS_ENV = "FASTDDS_BUILTIN_TRANSPORTS"
POD_TRANSPORTS = "UDPv4"
"""Fast DDS's transports in every ROS pod given a discovery server: UDP only. Every pod has a
/dev/shm of its own, but pods on one node's host network look like one host to Fast DDS,
which then sends their samples through shared memory the other pod cannot see."""


# --- the CNMPC command line ---------------------------------------------------------------
def spec_flag(path: tuple[str, ...]) -> str:
    """Return the flag of a spec path: ``("nmpc", "samplingTime")`` -> ``--nmpc-sampling-time``."""
    from cnmpc_fleet.spec.fields import camel_to_kebab

    return "--" + "-".join(camel_to_kebab(part) for part in path)


def nmpc_arguments(nmpc: NmpcSpec) -> list[str]:
    """Render the NMPC section as the flags `fleet cnmpc` accepts (every field, explicit)."""
    from cnmpc_fleet.spec.fields import leaf_paths
    from cnmpc_fleet.spec.model import FleetSpec
    from cnmpc_fleet.spec.parse import spec_to_dict

    values = spec_to_dict(nmpc)
    arguments: list[str] = []
    for leaf in leaf_paths(FleetSpec):
        if leaf.path[0] != "nmpc":
            continue
        value: Any = values
        for part in leaf.path[1:]:
            value = value[part]
        rendered = ",".join(str(v) for v in value) if isinstance(value, list) else str(value)
        arguments += [spec_flag(leaf.path), rendered]
    return arguments


def cnmpc_argv(
    controller: str,
    agents: tuple[int, ...] | list[int],
    generation: int,
    nmpc: NmpcSpec,
    http: str,
    use_sim_time: bool = False,
) -> list[str]:
    """The arguments of one CNMPC after the ``fleet`` executable, for a pod and the demo alike.

    ``http`` is where it serves its probes: ``$(POD_IP):<port>`` in a pod (the address the
    kubelet probes; the port from ``spec.pods``), ``127.0.0.1:0`` (a free port) on one machine.
    ``use_sim_time``: the controller steps on a stepped simulation's clock (`fleet demo
    --sim-time`); never in a pod.
    """
    return [
        "cnmpc",
        "--controller",
        controller,
        "--agent-ids",
        ",".join(str(agent) for agent in agents),
        "--generation",
        str(generation),
        "--http",
        http,
        *(["--use-sim-time"] if use_sim_time else []),
        *nmpc_arguments(nmpc),
    ]

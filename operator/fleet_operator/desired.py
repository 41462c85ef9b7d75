"""The objects a Fleet should own: one CNMPC Deployment and one Service per controller.

Pure functions in the spirit of sample-controller's ``newDeployment``: they take the spec and
the plan and return manifests; the kopf shell applies them.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from cnmpc_fleet.contracts import (
    AGENTS_ANNOTATION,
    CONTROLLER_LABEL,
    FLEET_LABEL,
    GENERATION_ANNOTATION,
    INSTANCE_ENV,
    MANAGED_BY,
    PART_OF,
    POD_TRANSPORTS,
    POD_TRANSPORTS_ENV,
    cnmpc_argv,
    discovery_server,
)
from cnmpc_fleet.spec.model import FleetSpec, PodSpec
from fleet_operator.plan import ControllerPlan, FleetPlan
from fleet_operator.resources import Quantities

__all__ = [
    "AGENTS_ANNOTATION",
    "CONTROLLER_LABEL",
    "FLEET_LABEL",
    "GENERATION_ANNOTATION",
    "MANAGED_BY",
]
HTTP_PORT_NAME = "http-metrics"
MAX_NAME_LENGTH = 63
MAX_PORT = 65535
POD_IP_ENV = "POD_IP"
TMP_VOLUME = "tmp"
PROGRESS_DEADLINE_SECONDS = 120


class NamingError(ValueError):
    """The Fleet's name (or its size) does not allow valid object names or ports."""


@dataclass(frozen=True)
class FleetRef:
    """Which Fleet the objects belong to."""

    name: str
    namespace: str


def object_name(fleet: FleetRef, controller: str) -> str:
    """Return ``<fleet>-<controller>``, the name of its Deployment and Service."""
    name = f"{fleet.name}-{controller}"
    if len(name) > MAX_NAME_LENGTH:
        raise NamingError(
            f"metadata.name: '{name}' would exceed {MAX_NAME_LENGTH} characters; "
            "use a shorter Fleet name"
        )
    return name


def selector_labels(fleet: FleetRef, controller: str) -> dict[str, str]:
    """Labels that select one controller's pods (immutable in a Deployment)."""
    return {
        "app.kubernetes.io/name": "cnmpc",
        "app.kubernetes.io/instance": object_name(fleet, controller),
        FLEET_LABEL: fleet.name,
        CONTROLLER_LABEL: controller,
    }


def common_labels(fleet: FleetRef, controller: str) -> dict[str, str]:
    """Selector labels plus the recommended ``app.kubernetes.io/*`` ones."""
    return {
        **selector_labels(fleet, controller),
        "app.kubernetes.io/component": "controller",
        "app.kubernetes.io/part-of": PART_OF,
        "app.kubernetes.io/managed-by": MANAGED_BY,
    }


def controller_index(controller: str) -> int:
    """Return ``k`` of a controller named ``cnmpc-<k>``."""
    index = controller.rpartition("-")[2]
    if not index.isdigit():
        raise NamingError(f"controller name {controller!r} does not end in -<index>")
    return int(index)


def http_port(pods: PodSpec, controller: str, slot: int = 0) -> int:
    """The controller's probe/metrics port: distinct per controller on the host network.

    On the host network every pod of a node shares the node's ports, so ``cnmpc-k`` serves
    on ``httpPort + 2k + slot``; ``slot`` (0 or 1) alternates with each rollout, so the
    surge pod of make-before-break never needs the port of the pod it replaces
    (``fleet_operator.ports``). With a pod network every pod uses ``httpPort``.
    """
    if pods.network != "host":
        return pods.http_port
    port = pods.http_port + 2 * controller_index(controller) + slot
    if port > MAX_PORT:
        raise NamingError(
            f"pods.httpPort: {pods.http_port} + 2 x {controller_index(controller)} for "
            f"{controller} exceeds port {MAX_PORT}; lower pods.httpPort"
        )
    return port


def node_selector(pods: PodSpec) -> dict[str, str]:
    """``pods.nodeSelector`` (``label=value,...``) as a map."""
    pairs = (item.split("=", 1) for item in pods.node_selector.split(",") if item)
    return {key: value for key, value in pairs}


def placement(pods: PodSpec) -> dict[str, Any]:
    """Pod-spec fields for the network and the nodes (only those that are set).

    Selecting nodes by a label also tolerates a NoSchedule taint with the same label and
    value: the dedicated-node pattern, so a node reserved that way takes these pods only.
    """
    fields: dict[str, Any] = {}
    if pods.network == "host":
        fields["hostNetwork"] = True
        fields["dnsPolicy"] = "ClusterFirstWithHostNet"
    selector = node_selector(pods)
    if selector:
        fields["nodeSelector"] = selector
        fields["tolerations"] = [
            {"key": key, "operator": "Equal", "value": value, "effect": "NoSchedule"}
            for key, value in selector.items()
        ]
    return fields


def discovery_env(fleet: FleetRef, pods: PodSpec) -> list[dict[str, Any]]:
    """ROS_DISCOVERY_SERVER from ``pods.discovery``: ``service``, the Fleet's discovery Service
    (deploy/discovery/, the chart's `discovery`); HOST:PORT, that server (the local cluster's:
    on the real node's host network, where no Service name resolves); ``loopback``, none, and
    the CLI's loopback profile keeps DDS on the node. With a server, Fast DDS uses UDP only
    (``contracts.POD_TRANSPORTS``)."""
    if pods.discovery == "loopback":
        return []
    server = (
        discovery_server(fleet.name, fleet.namespace)
        if pods.discovery == "service"
        else pods.discovery
    )
    return [
        {"name": "ROS_DISCOVERY_SERVER", "value": server},
        {"name": POD_TRANSPORTS_ENV, "value": POD_TRANSPORTS},
    ]


def kube_quantities(quantities: Quantities) -> dict[str, str]:
    """Render CPU/memory the way the apiserver canonicalises them (``1000m`` is ``1``)."""
    cores, rest = divmod(quantities.millicores, 1000)
    cpu = str(cores) if rest == 0 else f"{quantities.millicores}m"
    return {"cpu": cpu, "memory": f"{quantities.mebibytes}Mi"}


COMMAND_KEY_SECRET_KEY = "command.key"


def command_key_secret(fleet: FleetRef) -> str:
    """Return ``<fleet>-command-key``: the Secret whose ``command.key`` the controllers sign
    their commands with and the proxy verifies them with (docs/architecture.md)."""
    return f"{fleet.name}-command-key"


def command_key_env(fleet: FleetRef) -> dict[str, Any]:
    """$FLEET_COMMAND_KEY from the fleet's command-key Secret (optional: without it the
    controllers publish unsigned commands, which a proxy holding the key drops)."""
    ref = {"name": command_key_secret(fleet), "key": COMMAND_KEY_SECRET_KEY, "optional": True}
    return {"name": "FLEET_COMMAND_KEY", "valueFrom": {"secretKeyRef": ref}}


def container(
    fleet: FleetRef, spec: FleetSpec, controller: ControllerPlan, generation: int, slot: int = 0
) -> dict[str, Any]:
    """Return the CNMPC container: args carry the controller id, agents and NMPC arguments.

    The probes bind the pod's own IP (``--http $(POD_IP):port``): the address the kubelet
    probes, on a pod network and on the host network alike.
    """
    port = http_port(spec.pods, controller.name, slot)
    probe = {"httpGet": {"path": "/healthz", "port": HTTP_PORT_NAME}, "periodSeconds": 5}
    container_port: dict[str, Any] = {"name": HTTP_PORT_NAME, "containerPort": port}
    if spec.pods.network == "host":
        container_port["hostPort"] = port
    return {
        "name": "cnmpc",
        "image": spec.image,
        "args": cnmpc_argv(
            controller.name,
            controller.agents,
            generation,
            spec.nmpc,
            f"$({POD_IP_ENV}):{port}",
        ),
        "env": [
            command_key_env(fleet),
            *discovery_env(fleet, spec.pods),
            {"name": POD_IP_ENV, "valueFrom": {"fieldRef": {"fieldPath": "status.podIP"}}},
            # the instance id on its commands (the pod name's random suffix): with
            # spec.replicas > 1 the proxy forwards one instance per agent (hot standby)
            {"name": INSTANCE_ENV, "valueFrom": {"fieldRef": {"fieldPath": "metadata.name"}}},
        ],
        "ports": [{**container_port, "protocol": "TCP"}],
        "volumeMounts": [{"name": TMP_VOLUME, "mountPath": "/tmp"}],
        "resources": {
            "requests": kube_quantities(controller.resources.requests),
            "limits": kube_quantities(controller.resources.limits),
        },
        "readinessProbe": {
            **probe,
            "httpGet": {"path": "/readyz", "port": HTTP_PORT_NAME},
            "periodSeconds": 1,
        },
        "livenessProbe": {**probe, "initialDelaySeconds": 10, "failureThreshold": 3},
        "securityContext": {
            "runAsNonRoot": True,
            "allowPrivilegeEscalation": False,
            "readOnlyRootFilesystem": True,
            "capabilities": {"drop": ["ALL"]},
        },
    }


def deployment(
    fleet: FleetRef, spec: FleetSpec, controller: ControllerPlan, generation: int, slot: int = 0
) -> dict[str, Any]:
    """Return the Deployment of one controller (rolling update: make before break)."""
    labels = common_labels(fleet, controller.name)
    return {
        "apiVersion": "apps/v1",
        "kind": "Deployment",
        "metadata": {
            "name": object_name(fleet, controller.name),
            "namespace": fleet.namespace,
            "labels": labels,
            "annotations": {
                AGENTS_ANNOTATION: ",".join(str(agent) for agent in controller.agents),
                GENERATION_ANNOTATION: str(generation),
            },
        },
        "spec": {
            "replicas": spec.replicas,
            "selector": {"matchLabels": selector_labels(fleet, controller.name)},
            "strategy": {
                "type": "RollingUpdate",
                "rollingUpdate": {"maxSurge": 1, "maxUnavailable": 0},
            },
            # A rollout whose new pods are not ready after this long is stuck: the operator
            # then replaces it instead of waiting for it (fleet_operator.ports).
            "progressDeadlineSeconds": PROGRESS_DEADLINE_SECONDS,
            "template": {
                "metadata": {"labels": labels},
                "spec": {
                    "containers": [container(fleet, spec, controller, generation, slot)],
                    "volumes": [{"name": TMP_VOLUME, "emptyDir": {"sizeLimit": "64Mi"}}],
                    "terminationGracePeriodSeconds": 5,
                    "securityContext": {"runAsNonRoot": True, "runAsUser": 10001},
                    **placement(spec.pods),
                },
            },
        },
    }


def service(
    fleet: FleetRef, spec: FleetSpec, controller: ControllerPlan, slot: int = 0
) -> dict[str, Any]:
    """Return the Service exposing one controller's health and metrics port."""
    return {
        "apiVersion": "v1",
        "kind": "Service",
        "metadata": {
            "name": object_name(fleet, controller.name),
            "namespace": fleet.namespace,
            "labels": common_labels(fleet, controller.name),
        },
        "spec": {
            "selector": selector_labels(fleet, controller.name),
            "ports": [
                {
                    "name": HTTP_PORT_NAME,
                    "port": http_port(spec.pods, controller.name, slot),
                    "targetPort": HTTP_PORT_NAME,
                    "protocol": "TCP",
                }
            ],
        },
    }


def desired_objects(
    fleet: FleetRef,
    spec: FleetSpec,
    plan: FleetPlan,
    generations: dict[str, int],
    slots: Mapping[str, int] | None = None,
) -> list[dict[str, Any]]:
    """Return every object the Fleet should own; ``generations`` and ``slots`` per controller."""
    objects: list[dict[str, Any]] = []
    for controller in plan.controllers:
        generation = generations[controller.name]
        slot = (slots or {}).get(controller.name, 0)
        objects.append(deployment(fleet, spec, controller, generation, slot))
        objects.append(service(fleet, spec, controller, slot))
    return objects

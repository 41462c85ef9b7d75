"""The objects a Fleet should own: one CNMPC Deployment and one Service per controller.

Pure functions in the spirit of sample-controller's ``newDeployment``: they take the spec and
the plan and return manifests; the kopf shell applies them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from cnmpc_fleet.contracts import (
    AGENTS_ANNOTATION,
    CNMPC_HTTP_PORT,
    CONTROLLER_LABEL,
    FLEET_LABEL,
    GENERATION_ANNOTATION,
    MANAGED_BY,
    PART_OF,
    cnmpc_argv,
    discovery_server,
)
from cnmpc_fleet.spec.model import FleetSpec
from fleet_operator.plan import ControllerPlan, FleetPlan
from fleet_operator.resources import Quantities

__all__ = [
    "AGENTS_ANNOTATION",
    "CONTROLLER_LABEL",
    "FLEET_LABEL",
    "GENERATION_ANNOTATION",
    "MANAGED_BY",
]
HTTP_PORT = CNMPC_HTTP_PORT
HTTP_PORT_NAME = "http-metrics"
MAX_NAME_LENGTH = 63


class NamingError(ValueError):
    """The Fleet's name is too long to derive valid object names from."""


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
    fleet: FleetRef, spec: FleetSpec, controller: ControllerPlan, generation: int
) -> dict[str, Any]:
    """Return the CNMPC container: args carry the controller id, agents and NMPC arguments."""
    probe = {"httpGet": {"path": "/healthz", "port": HTTP_PORT_NAME}, "periodSeconds": 5}
    return {
        "name": "cnmpc",
        "image": spec.image,
        "args": cnmpc_argv(
            controller.name, controller.agents, generation, spec.nmpc, f"0.0.0.0:{HTTP_PORT}"
        ),
        "ports": [{"name": HTTP_PORT_NAME, "containerPort": HTTP_PORT, "protocol": "TCP"}],
        "env": [
            command_key_env(fleet),
            # DDS: the Fleet's discovery server (deploy/discovery/, the chart's `discovery`).
            {
                "name": "ROS_DISCOVERY_SERVER",
                "value": discovery_server(fleet.name, fleet.namespace),
            },
        ],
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
    fleet: FleetRef, spec: FleetSpec, controller: ControllerPlan, generation: int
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
            "template": {
                "metadata": {"labels": labels},
                "spec": {
                    "containers": [container(fleet, spec, controller, generation)],
                    "terminationGracePeriodSeconds": 5,
                    "securityContext": {"runAsNonRoot": True, "runAsUser": 10001},
                },
            },
        },
    }


def service(fleet: FleetRef, controller: ControllerPlan) -> dict[str, Any]:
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
                    "port": HTTP_PORT,
                    "targetPort": HTTP_PORT_NAME,
                    "protocol": "TCP",
                }
            ],
        },
    }


def desired_objects(
    fleet: FleetRef, spec: FleetSpec, plan: FleetPlan, generations: dict[str, int]
) -> list[dict[str, Any]]:
    """Return every object the Fleet should own; ``generations`` is per controller."""
    objects: list[dict[str, Any]] = []
    for controller in plan.controllers:
        generation = generations[controller.name]
        objects.append(deployment(fleet, spec, controller, generation))
        objects.append(service(fleet, controller))
    return objects

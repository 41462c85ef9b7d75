"""Generate the Fleet CustomResourceDefinition from the spec model."""

from __future__ import annotations

import dataclasses
from typing import Any

import yaml

from cnmpc_fleet.contracts import (
    API_GROUP,
    API_VERSION,
    CRD_NAME,
    KIND,
    PART_OF,
    PLURAL,
    SHORT_NAMES,
    SINGULAR,
)
from cnmpc_fleet.spec.fields import field_info, json_name
from cnmpc_fleet.spec.model import FleetSpec
from cnmpc_fleet.spec.schema import object_schema

CRD_FILE = f"deploy/crds/{CRD_NAME}.yaml"
FLEET_DESCRIPTION = "A swarm of UAVs controlled by centralized NMPCs in the cloud"

_QUANTITIES = {
    "type": "object",
    "properties": {"cpu": {"type": "string"}, "memory": {"type": "string"}},
}


def status_schema() -> dict[str, Any]:
    """Describe the status the operator writes (other keys, e.g. kopf's, are preserved)."""
    controller = {
        "type": "object",
        "properties": {
            "name": {"type": "string"},
            "agents": {"type": "array", "items": {"type": "integer"}},
            "generation": {"type": "integer"},
            "requests": _QUANTITIES,
            "limits": _QUANTITIES,
            "replicas": {"type": "integer"},
            "readyReplicas": {"type": "integer"},
            "restarts": {"type": "integer"},
        },
    }
    condition = {
        "type": "object",
        "required": ["type", "status"],
        "properties": {
            "type": {"type": "string"},
            "status": {"type": "string", "enum": ["True", "False", "Unknown"]},
            "reason": {"type": "string"},
            "message": {"type": "string"},
            "lastTransitionTime": {"type": "string", "format": "date-time"},
            "observedGeneration": {"type": "integer"},
        },
    }
    return {
        "type": "object",
        "x-kubernetes-preserve-unknown-fields": True,
        "properties": {
            "observedGeneration": {"type": "integer"},
            "assignmentGeneration": {"type": "integer"},
            "agents": {"type": "integer"},
            "controllerCount": {"type": "integer"},
            "readyControllers": {"type": "integer"},
            "controllers": {"type": "array", "items": controller},
            "migrations": {
                "type": "array",
                "items": {
                    "type": "object",
                    "properties": {
                        "agent": {"type": "integer"},
                        "from": {"type": "string", "nullable": True},
                        "to": {"type": "string"},
                    },
                },
            },
            "adaptive": {
                "type": "object",
                "description": "adaptive scheduling's state (operator/fleet_operator/adaptive.py)",
                "properties": {
                    "mode": {"type": "string", "enum": ["resize", "rollout"]},
                    "agentMax": {"type": "integer", "nullable": True},
                    "cpuBoostMillicores": {
                        "type": "object",
                        "additionalProperties": {"type": "integer"},
                    },
                    "decisions": {
                        "type": "array",
                        "items": {
                            "type": "object",
                            "properties": {
                                "time": {"type": "number"},
                                "kind": {"type": "string"},
                                "controller": {"type": "string"},
                                "message": {"type": "string"},
                            },
                        },
                    },
                },
            },
            "conditions": {
                "type": "array",
                "items": condition,
                "x-kubernetes-list-type": "map",
                "x-kubernetes-list-map-keys": ["type"],
            },
        },
    }


def printer_columns() -> list[dict[str, Any]]:
    """Columns of ``kubectl get fleets``."""
    return [
        {"name": "Agents", "type": "integer", "jsonPath": ".spec.agents"},
        {"name": "AgentMax", "type": "integer", "jsonPath": ".spec.agentMax", "priority": 1},
        {"name": "Controllers", "type": "integer", "jsonPath": ".status.controllerCount"},
        {"name": "ReadyControllers", "type": "integer", "jsonPath": ".status.readyControllers"},
        {
            "name": "Ready",
            "type": "string",
            "jsonPath": '.status.conditions[?(@.type=="Ready")].status',
        },
        {
            "name": "Degraded",
            "type": "string",
            "jsonPath": '.status.conditions[?(@.type=="Degraded")].status',
            "priority": 1,
        },
        {"name": "Age", "type": "date", "jsonPath": ".metadata.creationTimestamp"},
    ]


def scale_subresource() -> dict[str, str]:
    """The scale subresource: ``kubectl scale fleet NAME --replicas N`` sets the spec field
    the model marks ``scale`` (``agents``); the status reports the agents planned."""
    (field,) = [f for f in dataclasses.fields(FleetSpec) if field_info(f).scale]
    return {
        "specReplicasPath": f".spec.{json_name(field)}",
        "statusReplicasPath": f".status.{json_name(field)}",
    }


def fleet_crd() -> dict[str, Any]:
    """Return the Fleet CRD manifest (apiextensions.k8s.io/v1)."""
    spec_schema = object_schema(FleetSpec)
    spec_schema["description"] = "Desired state of the fleet (see docs/architecture.md)"
    return {
        "apiVersion": "apiextensions.k8s.io/v1",
        "kind": "CustomResourceDefinition",
        "metadata": {
            "name": CRD_NAME,
            "labels": {
                "app.kubernetes.io/name": "cnmpc-fleet",
                "app.kubernetes.io/part-of": PART_OF,
            },
        },
        "spec": {
            "group": API_GROUP,
            "scope": "Namespaced",
            "names": {
                "kind": KIND,
                "plural": PLURAL,
                "singular": SINGULAR,
                "shortNames": list(SHORT_NAMES),
                "listKind": f"{KIND}List",
            },
            "versions": [
                {
                    "name": API_VERSION,
                    "served": True,
                    "storage": True,
                    "subresources": {"status": {}, "scale": scale_subresource()},
                    "additionalPrinterColumns": printer_columns(),
                    "schema": {
                        "openAPIV3Schema": {
                            "type": "object",
                            "description": FLEET_DESCRIPTION,
                            "required": ["spec"],
                            "properties": {
                                "apiVersion": {"type": "string"},
                                "kind": {"type": "string"},
                                "metadata": {"type": "object"},
                                "spec": spec_schema,
                                "status": status_schema(),
                            },
                        }
                    },
                }
            ],
        },
    }


def render_crd() -> str:
    """Render the CRD as the YAML text committed under deploy/crds/."""
    header = "# Generated by `fleet crd` from cnmpc_fleet/spec/model.py. Do not edit by hand.\n"
    return header + yaml.safe_dump(fleet_crd(), sort_keys=False, width=100)

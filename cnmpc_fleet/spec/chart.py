"""Generate the Helm chart's values schema and CRD from the spec model.

The chart (`charts/cnmpc-fleet/`) installs the operator, a fleet's proxy and, optionally, the
Fleet itself. Its `fleet.spec` values *are* a Fleet spec: their JSON schema is the CRD's spec
schema (translated from OpenAPI 3.0 to JSON Schema draft 7, unknown keys refused, so a typo
fails `helm install` instead of being pruned). `values.yaml` is written by hand, commented
for its readers; a test keeps its `fleet.spec` equal to the model's defaults and every value valid
against the schema. `fleet crd --chart DIR` writes the schema and the CRD; a test keeps the
committed files equal to what this module renders.
"""

from __future__ import annotations

import copy
import json
from typing import Any

from cnmpc_fleet.spec.crd import render_crd
from cnmpc_fleet.spec.model import FleetSpec
from cnmpc_fleet.spec.schema import object_schema

EXAMPLE_AGENTS = 10
"""`fleet.spec.agents` has no default in the model (it is required); the chart's example."""

_DNS_LABEL = "^[a-z0-9]([-a-z0-9]*[a-z0-9])?$"
_RESOURCES = {
    "type": "object",
    "description": "Kubernetes resource requests and limits of the container",
    "properties": {
        "requests": {"type": "object", "additionalProperties": {"type": ["string", "number"]}},
        "limits": {"type": "object", "additionalProperties": {"type": ["string", "number"]}},
    },
    "additionalProperties": False,
}
_NODE_SELECTOR = {
    "type": "object",
    "description": "node labels the pod must match",
    "additionalProperties": {"type": "string"},
}
_TOLERATIONS = {
    "type": "array",
    "description": "Kubernetes tolerations of the pod (taints it may be scheduled despite)",
    "items": {"type": "object"},
}
_PLACEMENT = {"nodeSelector": _NODE_SELECTOR, "tolerations": _TOLERATIONS}


NUMERIC_STRING = r"^[-+]?([0-9]+\.?[0-9]*|\.[0-9]+)([eE][-+]?[0-9]+)?$"
"""What `helm --set` leaves a decimal as: it types integers and booleans but keeps ``0.3`` a
string. The schema takes such strings for number fields and the chart's `cnmpc-fleet.typed`
helper turns them into numbers, so ``--set fleet.spec.nmpc.samplingTime=0.2`` works."""


def to_json_schema(openapi: dict[str, Any]) -> dict[str, Any]:
    """Translate a structural OpenAPI 3.0 schema into JSON Schema draft 7.

    OpenAPI's boolean ``exclusiveMinimum`` becomes draft 7's bound; CEL rules
    (``x-kubernetes-validations``) are dropped, the apiserver still enforces them; objects
    refuse unknown properties; a number field also takes a decimal string
    (:data:`NUMERIC_STRING`), whose range the apiserver checks once the chart typed it.
    """
    schema = copy.deepcopy(openapi)
    for bound, flag in (("minimum", "exclusiveMinimum"), ("maximum", "exclusiveMaximum")):
        if schema.pop(flag, False) is True:
            schema[flag] = schema.pop(bound)
    schema.pop("x-kubernetes-validations", None)
    if schema.get("type") == "object" and "properties" in schema:
        schema["properties"] = {k: to_json_schema(v) for k, v in schema["properties"].items()}
        schema["additionalProperties"] = False
    if "items" in schema:
        schema["items"] = to_json_schema(schema["items"])
    if schema.get("type") == "number":
        described: dict[str, Any] = {
            k: schema.pop(k) for k in ("description", "default") if k in schema
        }
        schema = {
            **described,
            "anyOf": [schema, {"type": "string", "pattern": NUMERIC_STRING}],
        }
    return schema


def values_schema() -> dict[str, Any]:
    """Return the chart's `values.schema.json`."""
    spec = to_json_schema(object_schema(FleetSpec))
    spec.pop("required", None)  # agents has the chart's example default
    return {
        "$schema": "http://json-schema.org/draft-07/schema#",
        "title": "cnmpc-fleet chart values",
        "type": "object",
        "additionalProperties": False,
        "properties": {
            "image": {
                "type": "object",
                "additionalProperties": False,
                "properties": {
                    "repository": {"type": "string", "minLength": 1},
                    "tag": {"type": "string", "minLength": 1},
                    "pullPolicy": {"enum": ["Always", "IfNotPresent", "Never"]},
                },
            },
            "operator": {
                "type": "object",
                "additionalProperties": False,
                "properties": {
                    "resources": _RESOURCES,
                    **_PLACEMENT,
                    "healthPort": {"type": "integer", "minimum": 1024, "maximum": 65535},
                    "watchNamespaces": {
                        "type": "array",
                        "items": {"type": "string", "pattern": _DNS_LABEL},
                        "description": "namespaces the operator watches; empty: all",
                    },
                    "adaptive": {
                        "type": "boolean",
                        "description": "run the adaptive loop (solve times over ROS 2) for "
                        "Fleets with spec.adaptive.enabled",
                    },
                },
            },
            "proxy": {
                "type": "object",
                "additionalProperties": False,
                "properties": {
                    "enabled": {"type": "boolean"},
                    "nodePort": {"type": "integer", "minimum": 30000, "maximum": 32767},
                    "workers": {
                        "type": "integer",
                        "minimum": 1,
                        "maximum": 64,
                        "description": "proxy processes on the one UDP port (udp_proxy/README.md)",
                    },
                    "standby": {
                        "type": "boolean",
                        "description": "a warm standby proxy container in the pod that takes "
                        "the UDP port over when the proxy container dies (workers: 1 only)",
                    },
                    "linkKeySecret": {
                        "type": "string",
                        "description": "an existing Secret with key link.key; empty: the chart "
                        "creates one with a random key and keeps it across upgrades",
                    },
                    "createCommandKey": {
                        "type": "boolean",
                        "description": "create <fleet.name>-command-key with a random key (kept "
                        "across upgrades); false: you create that Secret (stable helm template "
                        "output for GitOps)",
                    },
                    "resources": _RESOURCES,
                    **_PLACEMENT,
                },
            },
            "discovery": {
                "type": "object",
                "additionalProperties": False,
                "properties": {
                    "enabled": {"type": "boolean"},
                    "port": {"type": "integer", "minimum": 1, "maximum": 65535},
                    "host": {
                        "type": "string",
                        "pattern": r"^([A-Za-z0-9]([A-Za-z0-9.-]*[A-Za-z0-9])?)?$",
                        "description": "where the ROS pods reach the discovery server (a node "
                        "IP on the host network); empty: its Service name",
                    },
                    "resources": _RESOURCES,
                    **_PLACEMENT,
                },
            },
            "planner": {
                "type": "object",
                "additionalProperties": False,
                "properties": {
                    "enabled": {"type": "boolean"},
                    "altitude": {"type": "number", "minimum": 0.2, "maximum": 100},
                    "crossEvery": {
                        "type": "number",
                        "minimum": 0,
                        "maximum": 3600,
                        "description": "airborne row neighbours swap every S s; 0: hover",
                    },
                    "resources": _RESOURCES,
                    **_PLACEMENT,
                },
            },
            "hostNetwork": {
                "type": "boolean",
                "description": "run the operator, proxy, planner and test pods on the node's "
                "network (as the Fleet's pods.network: host does for the CNMPCs)",
            },
            "testHook": {
                "type": "object",
                "additionalProperties": False,
                "properties": {**_PLACEMENT},
            },
            "fleet": {
                "type": "object",
                "additionalProperties": False,
                "properties": {
                    "create": {"type": "boolean"},
                    "name": {"type": "string", "pattern": _DNS_LABEL, "maxLength": 63},
                    "spec": spec,
                },
            },
        },
    }


def render_values_schema() -> str:
    """Render `values.schema.json`."""
    return json.dumps(values_schema(), indent=2, sort_keys=False) + "\n"


def chart_files() -> dict[str, str]:
    """Return every generated file of the chart, by path relative to the chart folder."""
    return {
        "crds/fleets.cnmpc.io.yaml": render_crd(),
        "values.schema.json": render_values_schema(),
    }

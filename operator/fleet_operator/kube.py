"""The operator's only Kubernetes API calls: list what a Fleet owns, apply, delete, status.

Every write is a server-side apply under one field manager (never get-then-replace), so
hand edits of fields we own are taken back and fields others own are left alone.
"""

from __future__ import annotations

import datetime
import json
from collections.abc import Iterable
from typing import Any

from kubernetes import client
from kubernetes.client.exceptions import ApiException

from cnmpc_fleet.contracts import API_GROUP as GROUP
from cnmpc_fleet.contracts import API_VERSION as VERSION
from cnmpc_fleet.contracts import PLURAL
from fleet_operator.capacity import NodeCapacity, node_capacity
from fleet_operator.desired import CONTROLLER_LABEL, FLEET_LABEL, MANAGED_BY
from fleet_operator.diff import ObjectKey

FIELD_MANAGER = "cnmpc-fleet-operator"
APPLY = "application/apply-patch+yaml"
JSON_PATCH = "application/json-patch+json"


class FleetApi:
    """Thin wrapper over the typed clients, returning plain camelCase JSON dicts."""

    def __init__(self, api_client: client.ApiClient | None = None) -> None:
        self.api_client = api_client or client.ApiClient()
        self.apps = client.AppsV1Api(self.api_client)
        self.core = client.CoreV1Api(self.api_client)
        self.custom = client.CustomObjectsApi(self.api_client)

    def owned(self, namespace: str, fleet: str) -> dict[ObjectKey, dict[str, Any]]:
        """Return the Deployments and Services labelled as this Fleet's, by (kind, name)."""
        selector = f"{FLEET_LABEL}={fleet},app.kubernetes.io/managed-by={MANAGED_BY}"
        found: dict[ObjectKey, dict[str, Any]] = {}
        listings = (
            (
                "Deployment",
                "apps/v1",
                self.apps.list_namespaced_deployment(
                    namespace, label_selector=selector, _preload_content=False
                ),
            ),
            (
                "Service",
                "v1",
                self.core.list_namespaced_service(
                    namespace, label_selector=selector, _preload_content=False
                ),
            ),
        )
        for kind, api_version, response in listings:
            for item in json.loads(response.data)["items"]:
                item.update(kind=kind, apiVersion=api_version)
                found[(kind, item["metadata"]["name"])] = item
        return found

    def apply(self, manifest: dict[str, Any]) -> None:
        """Server-side apply one Deployment or Service, taking ownership of our fields."""
        name, namespace = manifest["metadata"]["name"], manifest["metadata"]["namespace"]
        options = {"field_manager": FIELD_MANAGER, "force": True, "_content_type": APPLY}
        if manifest["kind"] == "Deployment":
            self.apps.patch_namespaced_deployment(name, namespace, manifest, **options)
        else:
            self.core.patch_namespaced_service(name, namespace, manifest, **options)

    def delete(self, namespace: str, key: ObjectKey) -> None:
        """Delete one owned object; already gone is fine."""
        kind, name = key
        try:
            if kind == "Deployment":
                self.apps.delete_namespaced_deployment(
                    name, namespace, propagation_policy="Background"
                )
            else:
                self.core.delete_namespaced_service(name, namespace)
        except ApiException as error:
            if error.status != 404:
                raise

    def nodes(self) -> list[NodeCapacity]:
        """Return every node's allocatable CPU and memory."""
        response = self.core.list_node(_preload_content=False)
        return [
            node_capacity(item["metadata"]["name"], item.get("status", {}).get("allocatable", {}))
            for item in json.loads(response.data)["items"]
        ]

    def pod_states(self, namespace: str, fleet: str) -> tuple[dict[str, str], dict[str, int]]:
        """Return ``{controller: scheduler message}`` of this Fleet's unschedulable pods and
        ``{controller: container restarts}`` summed over its pods (the kubelet's counts)."""
        response = self.core.list_namespaced_pod(
            namespace, label_selector=f"{FLEET_LABEL}={fleet}", _preload_content=False
        )
        stuck: dict[str, str] = {}
        restarts: dict[str, int] = {}
        for pod in json.loads(response.data)["items"]:
            controller = pod["metadata"].get("labels", {}).get(CONTROLLER_LABEL, "?")
            status = pod.get("status", {})
            for cond in status.get("conditions", []) or []:
                if cond.get("type") == "PodScheduled" and cond.get("status") == "False":
                    stuck[controller] = cond.get("message") or cond.get("reason", "")
            counts = [int(c.get("restartCount", 0)) for c in status.get("containerStatuses") or []]
            restarts[controller] = restarts.get(controller, 0) + sum(counts)
        return stuck, restarts

    def all_pods(self) -> list[dict[str, Any]]:
        """Return every pod of the cluster (the adaptive loop sums requests per node)."""
        response = self.core.list_pod_for_all_namespaces(_preload_content=False)
        return list(json.loads(response.data)["items"])

    def resize_pod(self, namespace: str, name: str, patch: dict[str, Any]) -> None:
        """Change a pod's container resources in place (the ``resize`` subresource)."""
        self.core.patch_namespaced_pod_resize(name, namespace, patch)

    def get_fleet(self, namespace: str, name: str) -> dict[str, Any] | None:
        """Return one Fleet, or None if it is gone."""
        try:
            response = self.custom.get_namespaced_custom_object(
                GROUP, VERSION, namespace, PLURAL, name, _preload_content=False
            )
        except ApiException as error:
            if error.status == 404:
                return None
            raise
        return json.loads(response.data)  # type: ignore[no-any-return]

    def list_fleets(self, namespaces: Iterable[str]) -> list[tuple[str, str]]:
        """Return (namespace, name) of every Fleet in ``namespaces`` (all when empty)."""
        watched = list(namespaces)
        if watched:
            responses = [
                self.custom.list_namespaced_custom_object(
                    GROUP, VERSION, namespace, PLURAL, _preload_content=False
                )
                for namespace in watched
            ]
        else:
            responses = [
                self.custom.list_cluster_custom_object(
                    GROUP, VERSION, PLURAL, _preload_content=False
                )
            ]
        return [
            (item["metadata"]["namespace"], item["metadata"]["name"])
            for response in responses
            for item in json.loads(response.data)["items"]
        ]

    def post_event(
        self, fleet: dict[str, Any], reason: str, message: str, kind: str = "Warning"
    ) -> None:
        """Record an Event on the Fleet, shown by ``kubectl describe fleet``."""
        meta = fleet["metadata"]
        stamp = datetime.datetime.now(datetime.UTC)
        body = {
            "metadata": {"generateName": f"{meta['name']}.", "namespace": meta["namespace"]},
            "involvedObject": {
                "apiVersion": fleet["apiVersion"],
                "kind": fleet["kind"],
                "name": meta["name"],
                "namespace": meta["namespace"],
                "uid": meta["uid"],
            },
            "reason": reason,
            "message": message[:1024],
            "type": kind,
            "source": {"component": FIELD_MANAGER},
            "firstTimestamp": stamp.strftime("%Y-%m-%dT%H:%M:%SZ"),
            "lastTimestamp": stamp.strftime("%Y-%m-%dT%H:%M:%SZ"),
            "count": 1,
        }
        self.core.create_namespaced_event(meta["namespace"], body)

    def replace_fleet_status(self, namespace: str, name: str, status: dict[str, Any]) -> None:
        """Replace a Fleet's status subresource with a JSON patch.

        Not a merge patch: merge patches read ``null`` as "delete this key", which would drop
        ``from: null`` from the migrations of agents that just joined.
        """
        self.custom.patch_namespaced_custom_object_status(
            GROUP,
            VERSION,
            namespace,
            PLURAL,
            name,
            [{"op": "add", "path": "/status", "value": status}],
            _content_type=JSON_PATCH,
        )


def apply_all(
    api: FleetApi,
    namespace: str,
    manifests: Iterable[dict[str, Any]],
    deletions: Iterable[ObjectKey],
) -> None:
    """Apply then delete, in that order (new controllers before old ones go)."""
    for manifest in manifests:
        api.apply(manifest)
    for key in deletions:
        api.delete(namespace, key)

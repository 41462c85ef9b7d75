"""What the adaptive policy sees of the cluster, and the pod resizes it asks for. Pure.

`controller_views` turns the Fleet status, the pods and the nodes into one `ControllerView`
per planned controller (its generation, agent count, planned CPU limit and its node's
unrequested CPU); `resize_patches` lists the in-place resizes (the pods' ``resize``
subresource) that bring every current pod of a boosted controller to its planned CPU plus
its boost, so a pod that was replaced or restarted gets its boost back on the next tick.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

from fleet_operator.adaptive import ROLLOUT, AdaptiveState, ControllerView
from fleet_operator.capacity import NodeCapacity, parse_quantity
from fleet_operator.desired import CONTROLLER_LABEL

CONTAINER = "cnmpc"
_DONE = {"Succeeded", "Failed"}


def millicores(text: Any) -> int:
    """Return a CPU quantity (``"1200m"``, ``"2"``) in millicores; 0 for none."""
    return int(parse_quantity(str(text)) * 1000) if text not in (None, "") else 0


def _container(pod: Mapping[str, Any]) -> Mapping[str, Any]:
    containers = pod.get("spec", {}).get("containers") or []
    return next((c for c in containers if c.get("name") == CONTAINER), {})


def _cpu(pod: Mapping[str, Any], kind: str) -> int:
    return millicores((_container(pod).get("resources") or {}).get(kind, {}).get("cpu"))


def node_room(pods: Iterable[Mapping[str, Any]], nodes: Iterable[NodeCapacity]) -> dict[str, int]:
    """Return each node's allocatable CPU minus the requests of the pods running on it."""
    room = {node.name: node.millicores for node in nodes}
    for pod in pods:
        node = pod.get("spec", {}).get("nodeName")
        if node in room and pod.get("status", {}).get("phase") not in _DONE:
            for container in pod["spec"].get("containers") or []:
                requests = (container.get("resources") or {}).get("requests") or {}
                room[node] -= millicores(requests.get("cpu"))
    return room


def controller_views(
    status: Mapping[str, Any],
    fleet_pods: Iterable[Mapping[str, Any]],
    room: Mapping[str, int],
    state: AdaptiveState,
) -> dict[str, ControllerView]:
    """Return the view of every controller in ``status.controllers``."""
    nodes: dict[str, str] = {}
    for pod in fleet_pods:
        controller = (pod.get("metadata", {}).get("labels") or {}).get(CONTROLLER_LABEL)
        node = pod.get("spec", {}).get("nodeName")
        if controller and node:
            nodes[controller] = node
    views = {}
    for entry in status.get("controllers") or []:
        name = str(entry["name"])
        limit = millicores((entry.get("limits") or {}).get("cpu"))
        if state.mode == ROLLOUT:
            limit -= state.boosts.get(name, 0)
        node = nodes.get(name)
        views[name] = ControllerView(
            generation=int(entry.get("generation", 0)),
            agents=len(entry.get("agents") or []),
            limit_millicores=limit,
            node_room_millicores=room.get(node) if node else None,
        )
    return views


def resize_patches(
    status: Mapping[str, Any], fleet_pods: Iterable[Mapping[str, Any]], state: AdaptiveState
) -> list[tuple[str, dict[str, Any]]]:
    """Return ``(pod name, resize patch)`` for every pod whose CPU differs from plan + boost."""
    planned = {
        str(e["name"]): (
            int(e.get("generation", 0)),
            millicores((e.get("requests") or {}).get("cpu")),
            millicores((e.get("limits") or {}).get("cpu")),
        )
        for e in status.get("controllers") or []
    }
    patches = []
    for pod in fleet_pods:
        meta = pod.get("metadata", {})
        controller = (meta.get("labels") or {}).get(CONTROLLER_LABEL)
        if controller not in planned or pod.get("status", {}).get("phase") in _DONE:
            continue
        _, request, limit = planned[controller]
        boost = state.boosts.get(controller, 0)
        want = (request + boost, limit + boost)
        if (_cpu(pod, "requests"), _cpu(pod, "limits")) == want:
            continue
        resources = {"requests": {"cpu": f"{want[0]}m"}, "limits": {"cpu": f"{want[1]}m"}}
        patch = {"spec": {"containers": [{"name": CONTAINER, "resources": resources}]}}
        patches.append((str(meta["name"]), patch))
    return patches

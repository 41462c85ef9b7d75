"""Which of its two ports each controller's next pods use on the host network.

On the host network a pod's probe port is a port of the node. A rolling update is
surge-first (make-before-break), so for a while the new pod and the pod it replaces run
side by side, possibly on the same node: they must not need the same port, or the new
pod stays Pending and the old one never goes. Controller ``cnmpc-k`` therefore has two
ports (``httpPort + 2k`` and ``+ 2k + 1``, the *slots*) and a template change moves to
the other slot, read from the live Deployment:

- the live pod template already is the desired one: keep its slot (nothing changes);
- it differs and the live rollout is complete: the other slot (the serving pods keep
  theirs);
- it differs while a rollout is still under way: keep the live slot. The serving pods
  are the older ones, on the other slot; the unready pods of the interrupted rollout,
  which hold this slot, are the ones the Deployment controller removes first.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from cnmpc_fleet.spec.model import FleetSpec
from fleet_operator.desired import FleetRef, controller_index, deployment, object_name
from fleet_operator.diff import ObjectKey, covers
from fleet_operator.plan import FleetPlan


def live_slot(spec: FleetSpec, controller: str, live: Mapping[str, Any]) -> int:
    """The slot of the live Deployment's pod template (0 when its port is neither)."""
    containers = live.get("spec", {}).get("template", {}).get("spec", {}).get("containers", [])
    ports = containers[0].get("ports", []) if containers else []
    port = ports[0].get("containerPort") if ports else None
    base = spec.pods.http_port + 2 * controller_index(controller)
    return 1 if port == base + 1 else 0


def rollout_complete(live: Mapping[str, Any]) -> bool:
    """Every replica runs the current template and is ready."""
    status = live.get("status") or {}
    replicas = int(live.get("spec", {}).get("replicas", 1))
    return (
        live.get("metadata", {}).get("generation") == status.get("observedGeneration")
        and int(status.get("updatedReplicas", 0)) >= replicas
        and int(status.get("readyReplicas", 0)) >= replicas
        and int(status.get("replicas", 0)) <= replicas
    )


def port_slots(
    fleet: FleetRef,
    spec: FleetSpec,
    plan: FleetPlan,
    generations: Mapping[str, int],
    live: Mapping[ObjectKey, Mapping[str, Any]],
) -> dict[str, int]:
    """The slot of every controller's desired pods (always 0 on a pod network)."""
    if spec.pods.network != "host":
        return {}
    slots: dict[str, int] = {}
    for controller in plan.controllers:
        current = live.get(("Deployment", object_name(fleet, controller.name)))
        if current is None:
            slots[controller.name] = 0
            continue
        slot = live_slot(spec, controller.name, current)
        wanted = deployment(fleet, spec, controller, generations[controller.name], slot)
        unchanged = covers(current.get("spec", {}).get("template"), wanted["spec"]["template"])
        flip = not unchanged and rollout_complete(current)
        slots[controller.name] = 1 - slot if flip else slot
    return slots

"""Which of its two ports each controller's next pods use on the host network, and when.

On the host network a pod's probe port is a port of the node. A rolling update is
surge-first (make-before-break), so for a while the new pod and the pod it replaces run
side by side, possibly on the same node: they must not need the same port, or the new
pod stays Pending and the old one never goes. Controller ``cnmpc-k`` therefore has two
ports (``httpPort + 2k`` and ``+ 2k + 1``, the *slots*), and a new pod template moves to
the other slot. Read from the live Deployment:

- its pod template already is the desired one: keep its slot (nothing changes);
- it differs and the live rollout has *settled* (every pod runs the current template, no
  older pod left): the other slot, applied now. Readiness is not part of it: a pod that was
  rolled out and then lost its readiness (a controller starved of CPU misses its solves) is
  no rollout under way, and waiting for it would hold the change for good, since such a
  rollout is never stuck either (the progress deadline only runs during a rollout; seen in
  the full experiment: the 4 -> 7 change never applied). Applying it is safe: with
  ``maxUnavailable: 0`` the Deployment controller removes the unready old pod only once
  the new one is available (its scale-down allowance, all pods - minAvailable - the new
  set's unavailable pods, is 2 - 1 - 1 = 0 until then);
- it differs while the live rollout is still under way: wait (the change is applied on
  the Deployment event that ends the rollout, seconds later). Applying now would make a
  third generation of pods whose slot is held by one of the two running ones, and the
  Deployment controller, counting a going pod as available, could remove the serving one
  first (seen on the real node: agents without a ready controller);
- unless that rollout is stuck (its Progressing condition says ProgressDeadlineExceeded):
  then apply at once on the live slot, which only the stuck, unready pods hold (the
  Deployment controller removes those first), so a bad template can always be replaced.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from cnmpc_fleet.spec.model import FleetSpec
from fleet_operator.desired import FleetRef, controller_index, deployment, object_name
from fleet_operator.diff import ObjectKey, covers
from fleet_operator.plan import FleetPlan


@dataclass(frozen=True)
class Rollouts:
    """Each controller's slot, and the controllers whose change waits for a rollout to end."""

    slots: dict[str, int]
    waiting: frozenset[str]


def live_slot(spec: FleetSpec, controller: str, live: Mapping[str, Any]) -> int:
    """The slot of the live Deployment's pod template (0 when its port is neither)."""
    containers = live.get("spec", {}).get("template", {}).get("spec", {}).get("containers", [])
    ports = containers[0].get("ports", []) if containers else []
    port = ports[0].get("containerPort") if ports else None
    base = spec.pods.http_port + 2 * controller_index(controller)
    return 1 if port == base + 1 else 0


def settled(live: Mapping[str, Any]) -> bool:
    """Every pod runs the current template; no pod of an older one is left (ready or not)."""
    status = live.get("status") or {}
    replicas = int(live.get("spec", {}).get("replicas", 1))
    return (
        live.get("metadata", {}).get("generation") == status.get("observedGeneration")
        and int(status.get("updatedReplicas", 0)) == replicas
        and int(status.get("replicas", 0)) == replicas
    )


def stuck(live: Mapping[str, Any]) -> bool:
    """The Deployment controller gave up waiting for this rollout (progressDeadlineSeconds)."""
    conditions = (live.get("status") or {}).get("conditions") or []
    return any(
        c.get("type") == "Progressing" and c.get("reason") == "ProgressDeadlineExceeded"
        for c in conditions
    )


def rollouts(
    fleet: FleetRef,
    spec: FleetSpec,
    plan: FleetPlan,
    generations: Mapping[str, int],
    live: Mapping[ObjectKey, Mapping[str, Any]],
) -> Rollouts:
    """Slots and waiting controllers (on a pod network: slot 0 and no waiting)."""
    slots: dict[str, int] = {}
    waiting: set[str] = set()
    if spec.pods.network != "host":
        return Rollouts(slots, frozenset())
    for controller in plan.controllers:
        current = live.get(("Deployment", object_name(fleet, controller.name)))
        if current is None:
            slots[controller.name] = 0
            continue
        slot = live_slot(spec, controller.name, current)
        wanted = deployment(fleet, spec, controller, generations[controller.name], slot)
        if covers(current.get("spec", {}).get("template"), wanted["spec"]["template"]):
            slots[controller.name] = slot
        elif settled(current):
            slots[controller.name] = 1 - slot
        elif stuck(current):
            slots[controller.name] = slot
        else:
            slots[controller.name] = slot
            waiting.add(controller.name)
    return Rollouts(slots, frozenset(waiting))

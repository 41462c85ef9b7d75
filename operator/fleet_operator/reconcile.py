"""One level-triggered reconcile step of a Fleet, as a pure function of what the cluster shows.

The kopf shell gathers the live objects, nodes and pod scheduling state, calls
:func:`reconcile`, applies the returned changes and writes the returned status.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from cnmpc_fleet.spec.model import FleetSpec
from cnmpc_fleet.spec.parse import SpecError, parse_spec
from fleet_operator.capacity import NodeCapacity, fits_somewhere
from fleet_operator.desired import (
    AGENTS_ANNOTATION,
    CONTROLLER_LABEL,
    GENERATION_ANNOTATION,
    FleetRef,
    NamingError,
    desired_objects,
)
from fleet_operator.diff import Changes, ObjectKey, changes
from fleet_operator.generations import Generations, next_generations
from fleet_operator.partition import PartitionError
from fleet_operator.plan import FleetPlan, make_plan
from fleet_operator.ports import Rollouts, rollouts
from fleet_operator.resources import ResourceModelError
from fleet_operator.status import Observed, Problem, condition, fleet_status

Adopt = Callable[[list[dict[str, Any]]], None]


@dataclass(frozen=True)
class ClusterView:
    """What the shell read from the apiserver for one Fleet."""

    live: Mapping[ObjectKey, Mapping[str, Any]]
    nodes: Sequence[NodeCapacity] = ()
    unschedulable: Mapping[str, str] = field(default_factory=dict)
    restarts: Mapping[str, int] = field(default_factory=dict)


@dataclass(frozen=True)
class Outcome:
    """What to change in the cluster and the status to report."""

    changes: Changes
    status: dict[str, Any]


def previous_assignment(
    status: Mapping[str, Any], live: Mapping[ObjectKey, Mapping[str, Any]]
) -> dict[str, tuple[list[int], int]]:
    """Return ``{controller: (agents, generation)}`` from status, else from live Deployments.

    The status is the record of what was planned; the Deployments' annotations are the
    fallback when the status was lost, so a restarted operator migrates nobody needlessly.
    """
    entries = status.get("controllers") or []
    if entries:
        return {
            str(entry["name"]): (
                [int(a) for a in entry.get("agents", [])],
                int(entry.get("generation", 0)),
            )
            for entry in entries
        }
    previous: dict[str, tuple[list[int], int]] = {}
    for (kind, _), manifest in live.items():
        if kind != "Deployment":
            continue
        meta = manifest.get("metadata", {})
        annotations = meta.get("annotations") or {}
        controller = (meta.get("labels") or {}).get(CONTROLLER_LABEL)
        text = annotations.get(AGENTS_ANNOTATION, "")
        if controller:
            agents = [int(a) for a in text.split(",") if a.strip().isdigit()]
            previous[controller] = (agents, int(annotations.get(GENERATION_ANNOTATION, 0)))
    return previous


def reconcile(
    fleet: FleetRef,
    raw_spec: Mapping[str, Any],
    metadata_generation: int,
    status: Mapping[str, Any],
    view: ClusterView,
    now: str,
    adopt: Adopt = lambda objects: None,
) -> Outcome:
    """Compute the changes and status for one Fleet."""
    try:
        spec = parse_spec(raw_spec)
        previous = previous_assignment(status, view.live)
        plan = make_plan(spec, {name: agents for name, (agents, _) in previous.items()})
        generations = next_generations(
            int(status.get("assignmentGeneration", 0)), previous, plan.assignment()
        )
        rolling = rollouts(fleet, spec, plan, generations.per_controller, view.live)
        objects = desired_objects(fleet, spec, plan, generations.per_controller, rolling.slots)
    except (SpecError, PartitionError, ResourceModelError, NamingError) as error:
        return _keep_running(status, metadata_generation, now, Problem("InvalidSpec", str(error)))
    too_big = [
        c.name
        for c in plan.controllers
        if view.nodes and not fits_somewhere(c.resources.requests, view.nodes)
    ]
    if too_big:
        problem = Problem(
            "RequestsExceedNodeCapacity",
            f"requests of {', '.join(too_big)} fit on no node's allocatable; "
            "running controllers are left unchanged",
        )
        return _keep_running(status, metadata_generation, now, problem)
    adopt(objects)
    observed = _observed(view, generations, spec)
    step = _wait_for_rollouts(changes(objects, view.live), rolling)
    step = _defer_deletions(step, plan, observed, spec.replicas)
    report = fleet_status(
        plan=plan,
        generations=generations,
        replicas=spec.replicas,
        observed=observed,
        problem=None,
        metadata_generation=metadata_generation,
        now=now,
        previous_conditions=status.get("conditions") or [],
    )
    if generations.fleet == int(status.get("assignmentGeneration", -1)):
        report["migrations"] = list(status.get("migrations") or [])
    return Outcome(step, report)


def _observed(view: ClusterView, generations: Generations, spec: FleetSpec) -> Observed:
    """Count a controller ready only when its current generation's pods are all ready."""
    ready: dict[str, int] = {}
    for (kind, _), manifest in view.live.items():
        if kind != "Deployment":
            continue
        controller = (manifest["metadata"].get("labels") or {}).get(CONTROLLER_LABEL)
        annotations = manifest["metadata"].get("annotations") or {}
        if controller not in generations.per_controller:
            continue
        current = int(annotations.get(GENERATION_ANNOTATION, -1))
        if current != generations.per_controller[controller]:
            ready[controller] = 0
            continue
        state = manifest.get("status") or {}
        rolled = manifest["metadata"].get("generation") == state.get("observedGeneration")
        # Pods of an older template may be among the ready ones: count them out (as if ready).
        older = int(state.get("replicas", 0)) - int(state.get("updatedReplicas", 0))
        count = min(
            int(state.get("readyReplicas", 0)) - max(older, 0),
            int(state.get("updatedReplicas", 0)),
        )
        ready[controller] = count if rolled and count >= 0 else 0
    return Observed(
        ready_replicas=ready,
        unschedulable=dict(view.unschedulable),
        restarts=dict(view.restarts),
    )


def _wait_for_rollouts(step: Changes, rolling: Rollouts) -> Changes:
    """Hold back the Deployment and Service of controllers whose rollout is under way."""
    kept = tuple(
        manifest
        for manifest in step.apply
        if (manifest["metadata"].get("labels") or {}).get(CONTROLLER_LABEL) not in rolling.waiting
    )
    return Changes(kept, step.delete)


def _defer_deletions(step: Changes, plan: FleetPlan, observed: Observed, replicas: int) -> Changes:
    """Delete surplus controllers only once every remaining one runs its new assignment.

    This is make-before-break at the Deployment level: agents that migrate away from a
    controller being removed keep being controlled until their new controller is ready.
    """
    all_ready = all(observed.ready_replicas.get(c.name, 0) >= replicas for c in plan.controllers)
    return step if all_ready else Changes(step.apply, ())


def _keep_running(
    status: Mapping[str, Any], metadata_generation: int, now: str, problem: Problem
) -> Outcome:
    """Report ``Degraded`` and change nothing, so running controllers are left alone."""
    previous = status.get("conditions") or []
    report = {key: value for key, value in status.items() if key != "kopf"}
    conditions = [c for c in previous if c.get("type") not in {"Degraded", "Ready"}]
    ready = next((c for c in previous if c.get("type") == "Ready"), None)
    report["conditions"] = [
        condition(
            "Ready", False, problem.reason, problem.message, now, previous, metadata_generation
        )
        if ready is None or ready.get("status") != "True"
        else ready,
        *conditions,
        condition(
            "Degraded", True, problem.reason, problem.message, now, previous, metadata_generation
        ),
    ]
    report["observedGeneration"] = metadata_generation
    return Outcome(Changes((), ()), report)

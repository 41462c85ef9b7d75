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
from fleet_operator.adaptive import (
    ROLLOUT,
    AdaptiveState,
    adapted_condition_fields,
    boosted_plan,
    effective_spec,
)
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
from fleet_operator.resources import ResourceModelError
from fleet_operator.status import Observed, Problem, condition, fleet_status

Adopt = Callable[[list[dict[str, Any]]], None]


@dataclass(frozen=True)
class ClusterView:
    """What the shell read from the apiserver for one Fleet."""

    live: Mapping[ObjectKey, Mapping[str, Any]]
    nodes: Sequence[NodeCapacity] = ()
    unschedulable: Mapping[str, str] = field(default_factory=dict)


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
    adaptive = AdaptiveState.from_status(status)
    try:
        spec = effective_spec(parse_spec(raw_spec), adaptive)
        previous = previous_assignment(status, view.live)
        plan = make_plan(spec, {name: agents for name, (agents, _) in previous.items()})
        if adaptive.mode == ROLLOUT and spec.adaptive.enabled:
            plan = boosted_plan(plan, adaptive.boosts, round(spec.resources.cpu_cap * 1000))
        generations = next_generations(
            int(status.get("assignmentGeneration", 0)), previous, plan.assignment()
        )
        objects = desired_objects(fleet, spec, plan, generations.per_controller)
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
    step = changes(objects, view.live)
    step = _defer_donors(step, plan, view.live, observed, spec.replicas)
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
    if spec.adaptive.enabled or "adaptive" in status:
        _report_adaptation(report, adaptive, status, metadata_generation, now)
    return Outcome(step, report)


def _report_adaptation(
    report: dict[str, Any],
    adaptive: AdaptiveState,
    status: Mapping[str, Any],
    metadata_generation: int,
    now: str,
) -> None:
    """Carry ``status.adaptive`` through and state it as the ``Adapted`` condition."""
    report["adaptive"] = adaptive.as_status()
    adapted, reason, message = adapted_condition_fields(adaptive)
    previous = status.get("conditions") or []
    report["conditions"] = [
        *report["conditions"],
        condition("Adapted", adapted, reason, message, now, previous, metadata_generation),
    ]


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
        count = min(int(state.get("readyReplicas", 0)), int(state.get("updatedReplicas", 0)))
        ready[controller] = count if rolled and count >= 0 else 0
    return Observed(ready_replicas=ready, unschedulable=dict(view.unschedulable))


def _live_agents(manifest: Mapping[str, Any]) -> list[int]:
    text = (manifest["metadata"].get("annotations") or {}).get(AGENTS_ANNOTATION, "")
    return [int(a) for a in text.split(",") if a.strip().isdigit()]


def _defer_donors(
    step: Changes,
    plan: FleetPlan,
    live: Mapping[ObjectKey, Mapping[str, Any]],
    observed: Observed,
    replicas: int,
) -> Changes:
    """Replace a controller that hands agents over only once their new controllers are ready.

    Make-before-break across controllers: while agent 6 migrates from cnmpc-1 to a cnmpc-2
    that is not ready yet, cnmpc-1's pods at the old generation keep flying it (the proxy
    forwards the active controller's commands until the new owner's first one), so cnmpc-1's
    Deployment keeps its old template until cnmpc-2 is ready at its generation. Then its
    rolling update is surge-first, so its own agents stay flown too.
    """
    owner = {agent: c.name for c in plan.controllers for agent in c.agents}
    waiting: set[str] = set()
    for (kind, _), manifest in live.items():
        controller = (manifest["metadata"].get("labels") or {}).get(CONTROLLER_LABEL)
        if kind != "Deployment" or controller is None:
            continue
        receivers = {
            owner[a] for a in _live_agents(manifest) if owner.get(a, controller) != controller
        }
        if any(observed.ready_replicas.get(r, 0) < replicas for r in receivers):
            waiting.add(controller)
    if not waiting:
        return step
    kept = tuple(
        manifest
        for manifest in step.apply
        if manifest["kind"] != "Deployment"
        or manifest["metadata"]["labels"].get(CONTROLLER_LABEL) not in waiting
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

"""The Fleet status the operator reports: per-controller state and conditions (pure)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from fleet_operator.desired import kube_quantities
from fleet_operator.generations import Generations
from fleet_operator.plan import FleetPlan


@dataclass(frozen=True)
class Observed:
    """What the cluster reports about a Fleet's controllers."""

    ready_replicas: Mapping[str, int] = field(default_factory=dict)
    unschedulable: Mapping[str, str] = field(default_factory=dict)
    restarts: Mapping[str, int] = field(default_factory=dict)
    """Container restarts per controller, summed over its current pods."""


@dataclass(frozen=True)
class Problem:
    """Why the Fleet is degraded (a condition reason in CamelCase and a message)."""

    reason: str
    message: str


def condition(
    kind: str,
    status: bool,
    reason: str,
    message: str,
    now: str,
    previous: Sequence[Mapping[str, Any]],
    generation: int,
) -> dict[str, Any]:
    """Return a condition, keeping ``lastTransitionTime`` when its status did not change."""
    text = "True" if status else "False"
    before = next((c for c in previous if c.get("type") == kind), None)
    since = before["lastTransitionTime"] if before and before.get("status") == text else now
    return {
        "type": kind,
        "status": text,
        "reason": reason,
        "message": message,
        "lastTransitionTime": since,
        "observedGeneration": generation,
    }


def controller_entries(
    plan: FleetPlan, generations: Generations, replicas: int, observed: Observed
) -> list[dict[str, Any]]:
    """Return ``status.controllers``."""
    return [
        {
            "name": controller.name,
            "agents": list(controller.agents),
            "generation": generations.per_controller[controller.name],
            "requests": kube_quantities(controller.resources.requests),
            "limits": kube_quantities(controller.resources.limits),
            "replicas": replicas,
            "readyReplicas": observed.ready_replicas.get(controller.name, 0),
            "restarts": observed.restarts.get(controller.name, 0),
        }
        for controller in plan.controllers
    ]


def fleet_status(
    *,
    plan: FleetPlan,
    generations: Generations,
    replicas: int,
    observed: Observed,
    problem: Problem | None,
    metadata_generation: int,
    now: str,
    previous_conditions: Sequence[Mapping[str, Any]] = (),
) -> dict[str, Any]:
    """Build the whole status: counts, controllers, migrations and conditions."""
    entries = controller_entries(plan, generations, replicas, observed)
    ready = sum(1 for entry in entries if entry["readyReplicas"] >= replicas)
    all_ready = ready == len(entries)
    problem = problem or _scheduling_problem(observed)
    total = sum(len(entry["agents"]) for entry in entries)

    def make(kind: str, status: bool, reason: str, message: str) -> dict[str, Any]:
        return condition(
            kind, status, reason, message, now, previous_conditions, metadata_generation
        )

    return {
        "observedGeneration": metadata_generation,
        "assignmentGeneration": generations.fleet,
        "agents": total,
        "controllerCount": len(entries),
        "readyControllers": ready,
        "controllers": entries,
        "migrations": [
            {"agent": m.agent, "from": m.source, "to": m.target} for m in plan.migrations
        ],
        "conditions": [
            make(
                "Ready",
                all_ready and problem is None,
                "AllControllersReady" if all_ready else "ControllersNotReady",
                f"{ready}/{len(entries)} controllers ready for {total} agents",
            ),
            make(
                "Progressing",
                not all_ready,
                "RollingOut" if not all_ready else "Converged",
                f"waiting for {len(entries) - ready} controllers"
                if not all_ready
                else "every controller runs its assignment",
            ),
            make(
                "Degraded",
                problem is not None,
                problem.reason if problem else "AsExpected",
                problem.message if problem else "no problems",
            ),
        ],
    }


def _scheduling_problem(observed: Observed) -> Problem | None:
    if not observed.unschedulable:
        return None
    names = ", ".join(sorted(observed.unschedulable))
    first = next(iter(sorted(observed.unschedulable.items())))[1]
    return Problem("Unschedulable", f"pods of {names} cannot be scheduled: {first}")

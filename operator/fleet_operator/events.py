"""The Normal Events a reconcile posts on its Fleet: scaling and migrations.

Pure: compares the status before and after one reconcile, so each change of the
assignment is announced once (a later pass with the same ``assignmentGeneration`` says
nothing), and ``kubectl describe fleet`` tells the story of the fleet.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class FleetEvent:
    """One Event: its reason (CamelCase) and a message for humans."""

    reason: str
    message: str
    kind: str = "Normal"


def assignment_events(before: Mapping[str, Any], after: Mapping[str, Any]) -> list[FleetEvent]:
    """Return the Events for the assignment change from ``before`` to ``after`` (or none)."""
    generation = after.get("assignmentGeneration")
    if generation is None or generation == before.get("assignmentGeneration"):
        return []
    events: list[FleetEvent] = []
    old_agents, new_agents = int(before.get("agents", 0)), int(after.get("agents", 0))
    old_count = int(before.get("controllerCount", 0))
    new_count = int(after.get("controllerCount", 0))
    if (old_agents, old_count) != (new_agents, new_count):
        events.append(
            FleetEvent(
                "Scaled",
                f"{old_agents} -> {new_agents} agents on {old_count} -> {new_count} "
                f"controllers (assignment generation {generation})",
            )
        )
    moves: dict[tuple[str, str], list[int]] = {}
    for move in after.get("migrations") or []:
        if move.get("from"):
            moves.setdefault((str(move["from"]), str(move["to"])), []).append(int(move["agent"]))
    if moves:
        parts = [
            f"agent{'s' if len(agents) > 1 else ''} {','.join(map(str, sorted(agents)))} "
            f"{source} -> {target}"
            for (source, target), agents in sorted(moves.items())
        ]
        events.append(
            FleetEvent(
                "Migrating",
                "; ".join(parts) + f" (make-before-break, assignment generation {generation})",
            )
        )
    return events

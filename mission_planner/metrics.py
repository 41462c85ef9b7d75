"""Prometheus metrics of the mission planner (`fleet planner --http`)."""

from __future__ import annotations

from cnmpc_fleet.http.probes import metric_lines
from mission_planner.node import PlannerNode


def render(node: PlannerNode) -> str:
    """Render the planner's counters and state as Prometheus text."""
    counters = node.counters
    label = f'fleet="{node.fleets.name}"'
    rows: list[tuple[str, str, str, dict[str, float]]] = [
        ("planner_steps_total", "Loop steps", "counter", {label: counters.steps}),
        (
            "planner_agent_patches_total",
            "Merge patches of spec.agents",
            "counter",
            {label: counters.patches},
        ),
        (
            "planner_assignments_published_total",
            "Assignments republished on /fleet/assignment",
            "counter",
            {label: counters.assignments},
        ),
        ("planner_refused_total", "Mission inputs refused", "counter", {label: counters.refused}),
        (
            "planner_api_errors_total",
            "Failed reads or writes of the Fleet",
            "counter",
            {label: counters.api_errors},
        ),
        ("planner_agents", "Agents in the Fleet", "gauge", {label: node.agents}),
        (
            "planner_mission_phase",
            "1 for the mission's current phase",
            "gauge",
            {f'{label},phase="{node.mission.phase.value}"': 1},
        ),
    ]
    lines = [line for row in rows for line in metric_lines(*row)]
    return "\n".join(lines) + "\n"

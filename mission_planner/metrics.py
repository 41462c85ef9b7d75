"""Prometheus metrics of the mission planner (`fleet planner --http`)."""

from __future__ import annotations

from cnmpc_fleet.http.probes import metric_lines
from mission_planner.node import PlannerNode


def render(node: PlannerNode) -> str:
    """Render the planner's counters and state as Prometheus text."""
    counters = node.counters
    label = f'fleet="{node.fleets.name}"'
    lines = [
        *metric_lines("planner_steps_total", "Loop steps", "counter", {label: counters.steps}),
        *metric_lines(
            "planner_agent_patches_total",
            "Merge patches of spec.agents",
            "counter",
            {label: counters.patches},
        ),
        *metric_lines(
            "planner_assignments_published_total",
            "Assignments republished on /fleet/assignment",
            "counter",
            {label: counters.assignments},
        ),
        *metric_lines(
            "planner_refused_total",
            "Mission inputs refused",
            "counter",
            {label: counters.refused},
        ),
        *metric_lines(
            "planner_api_errors_total",
            "Failed reads or writes of the Fleet",
            "counter",
            {label: counters.api_errors},
        ),
        *metric_lines("planner_agents", "Agents in the Fleet", "gauge", {label: node.agents}),
        *metric_lines(
            "planner_mission_phase",
            "1 for the mission's current phase",
            "gauge",
            {f'{label},phase="{node.mission.phase.value}"': 1},
        ),
    ]
    return "\n".join(lines) + "\n"

"""The fleet's assignment, as the operator reports it in the Fleet's status. Pure.

The operator records `status.assignmentGeneration` and, per controller, its name, agents and
generation (docs/architecture.md). The planner republishes exactly that on the latched
`/fleet/assignment`; it may do so as soon as the status shows it, because the proxy switches
an agent only on its new owner's first valid command (make-before-break) and the operator
keeps the old controller running until the new one is ready.
"""

from __future__ import annotations

from typing import Any

from cnmpc_fleet.ros.fleet_msgs import Assignment, ControllerAssignment


def assignment_from_status(fleet: str, status: dict[str, Any] | None) -> Assignment | None:
    """Return the assignment in ``status`` (a Fleet's status, camelCase), or None if none yet."""
    if not status or status.get("assignmentGeneration") is None:
        return None
    controllers = [
        ControllerAssignment(
            name=str(entry["name"]),
            agents=[int(agent) for agent in entry.get("agents", [])],
            generation=int(entry.get("generation", 0)),
        )
        for entry in status.get("controllers", [])
    ]
    return Assignment(
        generation=int(status["assignmentGeneration"]), fleet=fleet, controllers=controllers
    )


def owners(assignment: Assignment | None) -> dict[int, str]:
    """Return each agent's controller; an agent listed under two controllers has none."""
    found: dict[int, str] = {}
    shared: set[int] = set()
    for controller in assignment.controllers if assignment else []:
        for agent in controller.agents:
            if agent in found and found[agent] != controller.name:
                shared.add(agent)
            found[agent] = controller.name
    return {agent: name for agent, name in found.items() if agent not in shared}


def migrating(fleet: dict[str, Any]) -> bool:
    """Say whether a Fleet (as the API returns it) is between two assignments: the operator
    has not taken ``spec.agents`` into its status yet, or its ``Progressing`` condition says
    that some controller does not run its assignment yet (the old pods still fly agents)."""
    status = fleet.get("status") or {}
    if not status:
        return False
    wanted = fleet.get("spec", {}).get("agents")
    if wanted is not None and int(status.get("agents", -1)) != int(wanted):
        return True
    return any(
        c.get("type") == "Progressing" and c.get("status") == "True"
        for c in status.get("conditions") or []
    )

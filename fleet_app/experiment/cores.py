"""Whether this machine has the cores a Fleet's CPU limits need, per phase and per migration. Pure.

During a make-before-break migration the old controllers keep their limits until the new ones
are ready, so the node then carries both sets. On the 2-core machine of this project the
experiment's 7 -> 10 migration needs 2.06 cores of limits: the limits are ceilings, not what
the pods use (about half, measured), but a machine with fewer cores than they add up to cannot
give every pod its limit at once, and the summary says so plainly.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from cnmpc_fleet.spec.model import ResourceModel
from fleet_operator.partition import controller_count, even_sizes
from fleet_operator.resources import controller_resources


def fleet_limit_cores(agents: int, agent_max: int, model: ResourceModel) -> float:
    """The sum of the CPU limits [cores] of a Fleet of ``agents`` at ``agent_max`` (Eq. 1b)."""
    sizes = even_sizes(agents, controller_count(agents, agent_max))
    millicores: int = sum(controller_resources(size, model).limits.millicores for size in sizes)
    return millicores / 1000


def migration_cores(
    schedule: Sequence[int], agent_max: int, model: ResourceModel, cores: int
) -> dict[str, Any]:
    """Per phase of ``schedule`` (in flight order): its limits, and during the migration into
    it the old and new Fleets' limits together, against the machine's ``cores``."""
    phases = []
    previous: int | None = None
    for agents in schedule:
        need = fleet_limit_cores(agents, agent_max, model)
        during = need + (fleet_limit_cores(previous, agent_max, model) if previous else 0.0)
        phases.append(
            {
                "agents": agents,
                "limit_cores": round(need, 3),
                "during_migration_cores": round(during, 3) if previous else None,
                "fits": during <= cores,
            }
        )
        previous = agents
    return {"cores": cores, "phases": phases, "fits": all(p["fits"] for p in phases)}


def cores_lines(check: dict[str, Any], agent_max: int) -> list[str]:
    """`migration_cores` as plain sentences."""
    lines = []
    previous: int | None = None
    for phase in check["phases"]:
        verdict = "fits" if phase["fits"] else "MORE than this machine has"
        during = phase["during_migration_cores"]
        lines.append(
            f"{phase['agents']} agents at agentMax {agent_max}: limits {phase['limit_cores']:.2f}"
            " cores"
            + (f", {during:.2f} during the migration from {previous}" if during else "")
            + f" ({check['cores']} cores here: {verdict})"
        )
        previous = phase["agents"]
    return lines

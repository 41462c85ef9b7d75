"""Which controller's commands reach each agent: the assignment protocol of docs/architecture.md.

Pure. For each agent the router holds the *active* (controller, generation) pair whose
commands are forwarded, and the owner of the agent in the latest assignment:

1. a command from the owner, at the owner's generation or later and newer than the active
   pair's generation, makes that pair active (make-before-break: the switch happens on the
   new owner's first valid command, never when the assignment arrives);
2. a command from the active pair is forwarded until then, so an agent in migration stays
   controlled;
3. anything else is dropped: ``not_owner``, ``stale_generation``, ``no_assignment``.

Every switch raises the active generation strictly, and a pair is forwarded only while it
is active or when it takes over, so a pair that lost an agent can never command it again:
its generation is below the active one from then on. A new owner always has a higher
generation than the pair it replaces, because the operator gives every controller whose
agent set changes the new fleet generation.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum

from cnmpc_fleet.ros.fleet_msgs import Assignment


class CommandDrop(StrEnum):
    """Why the proxy did not forward a command, in the order it checks."""

    NON_FINITE = "non_finite"
    """A NaN or infinite roll, pitch, yaw rate or thrust."""
    OUT_OF_BOUNDS = "out_of_bounds"
    """A set-point or generation outside the wire's bounds (udp_proxy/wire/bounds.py), which
    the agent would drop."""
    MALFORMED = "malformed"
    """A controller id the wire cannot carry (over 32 UTF-8 bytes, or a NUL inside)."""
    WRONG_AGENT = "wrong_agent"
    """``agent_id`` differs from the agent of the topic it came on."""
    BAD_SIGNATURE = "bad_signature"
    """With a command key: the tag in ``header.frame_id`` is missing or does not verify."""
    UNKNOWN_AGENT = "unknown_agent"
    """No return address: the agent was never heard from, or it left."""
    REPLAYED = "replayed"
    """With a command key: a sequence at or below one already forwarded from the same
    (controller, generation)."""
    UNKNOWN_ODOMETRY = "unknown_odometry"
    """``odometry_stamp`` names no recent odometry of the agent, so nothing can be echoed."""
    NO_ASSIGNMENT = "no_assignment"
    """No assignment of this fleet received yet."""
    NOT_OWNER = "not_owner"
    """Neither the agent's owner in the latest assignment nor its active controller."""
    STALE_GENERATION = "stale_generation"
    """The owner, but of a generation older than its assignment or the active one."""
    STANDBY_INSTANCE = "standby_instance"
    """A valid command of the active pair from an instance that does not drive the agent
    (hot standby, ``spec.replicas > 1``): kept as the agent's standby command, not sent."""


@dataclass(frozen=True, order=True)
class Pair:
    """A controller acting under one generation (one pod of a Deployment, in a cluster)."""

    controller: str
    generation: int


@dataclass
class AssignmentStats:
    """Assignments taken and ignored."""

    accepted: int = 0
    stale: int = 0
    """older than the one in force (a restarted publisher's latched sample, reordering)"""
    other_fleet: int = 0
    conflicts: int = 0
    """agents listed under two controllers in one assignment: they get no owner"""


@dataclass
class Router:
    """The routing state of one proxy: latest assignment, owners and active pairs."""

    fleet: str | None = None
    """Only assignments of this fleet count; None takes any."""
    generation: int | None = None
    owners: dict[int, Pair] = field(default_factory=dict)
    active: dict[int, Pair] = field(default_factory=dict)
    stats: AssignmentStats = field(default_factory=AssignmentStats)

    def on_assignment(self, assignment: Assignment) -> bool:
        """Take ``assignment`` if it is of this fleet and not older; return whether it was.

        An equal generation is taken again (a latched sample delivered twice is the same
        map); an older one is ignored, since generations only grow.
        """
        if self.fleet is not None and assignment.fleet != self.fleet:
            self.stats.other_fleet += 1
            return False
        if self.generation is not None and assignment.generation < self.generation:
            self.stats.stale += 1
            return False
        self.generation = assignment.generation
        self.owners = self._owners(assignment)
        self.stats.accepted += 1
        return True

    def _owners(self, assignment: Assignment) -> dict[int, Pair]:
        owners: dict[int, Pair] = {}
        conflicted: set[int] = set()
        for controller in assignment.controllers:
            pair = Pair(controller.name, controller.generation)
            for agent in controller.agents:
                if agent in owners and owners[agent] != pair:
                    conflicted.add(agent)
                owners[agent] = pair
        self.stats.conflicts += len(conflicted)
        for agent in conflicted:
            del owners[agent]
        return owners

    def route(self, agent_id: int, controller: str, generation: int) -> Pair | CommandDrop:
        """Decide one command (already checked otherwise valid); commits a switch."""
        if self.generation is None:
            return CommandDrop.NO_ASSIGNMENT
        pair = Pair(controller, generation)
        active = self.active.get(agent_id)
        if pair == active:
            return pair
        owner = self.owners.get(agent_id)
        if owner is None or owner.controller != controller:
            return CommandDrop.NOT_OWNER
        if generation < owner.generation or (
            active is not None and generation <= active.generation
        ):
            return CommandDrop.STALE_GENERATION
        self.active[agent_id] = pair
        return pair

"""The mission: grounded, airborne or landing, and each agent's target in that phase. Pure.

Commands come as text (`/fleet/mission/command`: ``takeoff``, ``land``) and a desired agent
count (`/fleet/mission/desired_agents`). Targets follow from where the agents *are* (their
odometry), not from a map: at take-off each agent is anchored at its current (x, y) and
rises to ``altitude``; an agent that joins while airborne is anchored where it first reports;
``land`` brings every anchored agent down to the ground under its anchor, and once all are
within ``touchdown`` of it the mission is grounded again (no more references: each CNMPC keeps
its agents at the last one).

With a `Crossing`, neighbours exchange anchors in turns while airborne (time counted from
the first `targets` call after take-off, on the caller's clock, wall time in the node), so
agents really move and cross instead of hovering in a line. While the fleet migrates (`hold`:
the node says so from the Fleet's status) the swaps in force when it began stay in force, so
no target moves (a swap under way finishes) until the first home step that begins after the
migration (a held swap undone at the start of another row's swap would move neighbouring rows
at once: seen in a full run, 0.40 m); an agent that joins meanwhile climbs above its start.
A CNMPC keeps clear only of its own agents, and during a hand-over two controllers fly
neighbouring agents, each with a start transient: a pair sent back home then swung agent 7 of
the new controller 0.86 m out of its row, 0.80 m from agent 2 of the old one (rSafe 0.8).

`snapshot` / `restore` carry the phase, the anchors and the take-off time across a restart
of the planner (the node keeps them in an annotation of its Fleet): a planner that came back
while the fleet is airborne must still land it where it took off.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

from cnmpc_fleet.spec.fields import field_info
from cnmpc_fleet.spec.model import FleetSpec
from mission_planner.formation import Crossing, Point, always_together, swapped

COMMANDS = ("takeoff", "land")


def _agents_bounds() -> tuple[int, int]:
    (agents,) = [f for f in dataclasses.fields(FleetSpec) if f.name == "agents"]
    info = field_info(agents)
    assert info.minimum is not None and info.maximum is not None
    return int(info.minimum), int(info.maximum)


AGENTS_MIN, AGENTS_MAX = _agents_bounds()


class Phase(StrEnum):
    """What the fleet is doing."""

    GROUNDED = "grounded"
    AIRBORNE = "airborne"
    LANDING = "landing"


@dataclass(frozen=True)
class Refused:
    """A mission input that was not taken, and why."""

    reason: str


@dataclass
class Mission:
    """The mission's state; feed it commands and odometry, read targets from it."""

    altitude: float = 1.0
    """m: hover height above the ground."""
    touchdown: float = 0.1
    """m: an agent this close to the ground has landed."""
    phase: Phase = Phase.GROUNDED
    desired_agents: int | None = None
    """the last count asked for (None: whatever the Fleet says)"""
    positions: dict[int, Point] = field(default_factory=dict)
    anchors: dict[int, tuple[float, float]] = field(default_factory=dict)
    crossing: Crossing | None = None
    """swap neighbours in turns while airborne (None: hover at the anchors)"""
    airborne_since: float | None = None
    """the caller's clock [s] at the first `targets` after take-off"""
    joined_at: dict[int, float] = field(default_factory=dict)
    """the caller's clock [s] when an agent that joined in flight was anchored"""
    held: tuple[float, float | None] | None = None
    """the caller's clock [s] when the last migration began and ended (None: not yet)"""

    def command(self, text: str) -> Refused | None:
        """Take ``takeoff`` or ``land``; refuse anything else."""
        word = text.strip().lower()
        if word == "takeoff":
            if self.phase is not Phase.AIRBORNE:
                self.anchors = {a: (p[0], p[1]) for a, p in self.positions.items()}
                self.phase = Phase.AIRBORNE
                self.airborne_since = None
                self.joined_at = {}
            return None
        if word == "land":
            if self.phase is Phase.AIRBORNE:
                self.phase = Phase.LANDING
            return None
        return Refused(f"unknown mission command {text!r}; use one of {', '.join(COMMANDS)}")

    def desire(self, agents: int) -> Refused | None:
        """Ask for ``agents`` agents; refuse a count the Fleet spec would refuse."""
        if not AGENTS_MIN <= agents <= AGENTS_MAX:
            return Refused(f"desired agents must be {AGENTS_MIN}..{AGENTS_MAX}, got {agents}")
        self.desired_agents = agents
        return None

    def observe(self, agent_id: int, position: Point) -> None:
        """Record an agent's latest position (world, ENU)."""
        self.positions[agent_id] = position

    def forget(self, agent_id: int) -> None:
        """Drop an agent that left the fleet."""
        self.positions.pop(agent_id, None)
        self.anchors.pop(agent_id, None)
        self.joined_at.pop(agent_id, None)

    def hold(self, now: float, migrating: bool) -> None:
        """Say at ``now`` (the caller's clock [s]) whether the fleet is migrating: a step that
        begins while it is keeps the swaps in force when the migration began, so no target
        moves until the first home step that begins after it."""
        if migrating and (self.held is None or self.held[1] is not None):
            self.held = (now, None)
        elif not migrating and self.held is not None and self.held[1] is None:
            self.held = (self.held[0], now)

    def _crossing_time(self, elapsed: float) -> float:
        """The time after take-off whose swaps apply ``elapsed`` s after it: ``elapsed``
        itself, or the start of the last migration for a step that began during it or after
        it but before the first home step: a held swap is undone only in a home step, as in
        the unheld schedule (neighbouring rows never move at once)."""
        if self.held is None or self.crossing is None or self.airborne_since is None:
            return elapsed
        began = self.held[0] - self.airborne_since
        if self.crossing.began_before(elapsed, began):
            return elapsed
        ended = None if self.held[1] is None else self.held[1] - self.airborne_since
        if ended is not None and self.crossing.home_step_since(elapsed, ended):
            return elapsed
        return max(began, 0.0)

    def needs_position(self, agent_id: int) -> bool:
        """Say whether the targets depend on where the agent is now.

        Grounded, the next take-off anchors every agent where it stands; landing, the mission
        grounds once every agent is down; airborne, only an agent without an anchor yet (one
        that joined) needs its position once. An anchored agent's targets while airborne are
        its anchor (and the crossing's swaps), whatever its odometry says.
        """
        return self.phase is not Phase.AIRBORNE or agent_id not in self.anchors

    def drop_position(self, agent_id: int) -> None:
        """Forget where the agent was last seen (its anchor stays): a position no longer
        followed must not stand for a current one later, e.g. a take-off's ground position
        taken for a touchdown when landing starts."""
        self.positions.pop(agent_id, None)

    def targets(
        self,
        agents: Iterable[int],
        now: float = 0.0,
        together: Callable[[int, int], bool] = always_together,
    ) -> dict[int, Point]:
        """Return the target of every agent of ``agents`` that has one in this phase.

        ``now`` is the caller's clock [s] (it times the `crossing`); ``together`` says whether
        one controller flies both agents of a pair (only such pairs cross).
        """
        agents = list(agents)
        if self.phase is Phase.GROUNDED:
            return {}
        if self.phase is Phase.AIRBORNE:
            for agent_id in agents:
                if agent_id not in self.anchors and agent_id in self.positions:
                    x, y, _ = self.positions[agent_id]
                    self.anchors[agent_id] = (x, y)
                    if self.airborne_since is not None:
                        self.joined_at[agent_id] = now
            height = self.altitude
        else:
            height = 0.0
            if self._all_down():
                self.phase = Phase.GROUNDED
                return {}
        points = {a: (*self.anchors[a], height) for a in agents if a in self.anchors}
        if self.phase is Phase.AIRBORNE and self.crossing is not None:
            if self.airborne_since is None:
                self.airborne_since = now
            elapsed = self._crossing_time(now - self.airborne_since)
            crossing = [
                agent
                for agent in points
                if self.crossing.may_cross(
                    elapsed, self.joined_at.get(agent, self.airborne_since) - self.airborne_since
                )
            ]
            for first, second in self.crossing.pairs(crossing, elapsed, together):
                points = swapped(points, first, second)
        return points

    def snapshot(self) -> dict[str, Any]:
        """Return the phase and anchors as JSON-ready data."""
        data: dict[str, Any] = {
            "phase": self.phase.value,
            "anchors": {str(a): [x, y] for a, (x, y) in sorted(self.anchors.items())},
        }
        if self.airborne_since is not None:
            data["airborneSince"] = self.airborne_since
        if self.joined_at:
            data["joinedAt"] = {str(a): t for a, t in sorted(self.joined_at.items())}
        return data

    def restore(self, data: Any) -> Refused | None:
        """Take back a `snapshot`; refuse (and change nothing) if it is not one."""
        try:
            phase = Phase(data["phase"])
            anchors = {
                int(agent): (float(xy[0]), float(xy[1])) for agent, xy in data["anchors"].items()
            }
            since = data.get("airborneSince")
            since = None if since is None else float(since)
            joined = {int(agent): float(t) for agent, t in (data.get("joinedAt") or {}).items()}
        except (KeyError, TypeError, ValueError, IndexError, AttributeError) as error:
            return Refused(f"not a mission snapshot: {error!r}")
        self.phase, self.anchors, self.airborne_since = phase, anchors, since
        self.joined_at = joined
        return None

    def _all_down(self) -> bool:
        return all(
            agent_id in self.positions and self.positions[agent_id][2] <= self.touchdown
            for agent_id in self.anchors
        )

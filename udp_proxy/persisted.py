"""What a proxy keeps across a restart, and its JSON form. Pure: the shell does the file I/O.

A restarted proxy would otherwise forget three things:

* the assignment in force (until the latched `/fleet/assignment` sample arrives again), so
  an older one from a restarted publisher could be taken;
* each agent's *active* (controller, generation), so an agent in migration would wait for
  its new owner's first command instead of staying with the old one;
* each agent's replay windows, so a frame captured before the restart could be replayed
  once after it (and, being the newest, point the agent's return address elsewhere).

Restoring an older snapshot than the last state is always safe: generations only grow, so
the assignment and active pairs can only be superseded, never overruled by what was saved;
a replay floor below the true one re-opens only the frames accepted after the save.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any

from udp_proxy.core import ProxyCore
from udp_proxy.routing import Pair
from udp_proxy.wire.frames import FrameType

FORMAT_VERSION = 1


class StateError(ValueError):
    """A state file that is not one this proxy wrote (or not for this fleet)."""


@dataclass(frozen=True)
class ProxyState:
    """The routing state and the replay floors of one proxy at one moment."""

    fleet: str | None
    saved_ns: int
    generation: int | None
    owners: dict[int, Pair] = field(default_factory=dict)
    active: dict[int, Pair] = field(default_factory=dict)
    replay_floors: dict[tuple[int, FrameType], int] = field(default_factory=dict)


def capture(core: ProxyCore, now_ns: int) -> ProxyState:
    """Copy what a restart needs out of `core` (call under the core's lock)."""
    router = core.router
    return ProxyState(
        fleet=router.fleet,
        saved_ns=now_ns,
        generation=router.generation,
        owners=dict(router.owners),
        active=dict(router.active),
        replay_floors=core.receiver.window.highest(),
    )


def restore(core: ProxyCore, state: ProxyState) -> None:
    """Put a saved state into a fresh `core`; refuse a state of another fleet."""
    if state.fleet != core.router.fleet:
        raise StateError(
            f"the state file is of fleet {state.fleet!r}, this proxy serves {core.router.fleet!r}"
        )
    router = core.router
    router.generation = state.generation
    router.owners = dict(state.owners)
    router.active = dict(state.active)
    for (agent_id, kind), sequence in state.replay_floors.items():
        core.receiver.window.refuse_up_to(agent_id, kind, sequence)


def to_json(state: ProxyState) -> str:
    """Render `state` as the state file's JSON (one object, keys sorted)."""
    data = {
        "version": FORMAT_VERSION,
        "fleet": state.fleet,
        "savedNs": state.saved_ns,
        "generation": state.generation,
        "owners": _pairs_to_json(state.owners),
        "active": _pairs_to_json(state.active),
        "replayFloors": [
            [agent_id, kind.name.lower(), sequence]
            for (agent_id, kind), sequence in sorted(state.replay_floors.items())
        ],
    }
    return json.dumps(data, sort_keys=True)


def from_json(text: str) -> ProxyState:
    """Parse a state file; raise StateError saying what is wrong with it."""
    try:
        data = json.loads(text)
        if not isinstance(data, dict) or data.get("version") != FORMAT_VERSION:
            raise StateError(f"not a version-{FORMAT_VERSION} proxy state file")
        return ProxyState(
            fleet=_optional(data["fleet"], str),
            saved_ns=_integer(data["savedNs"]),
            generation=_optional(data["generation"], int),
            owners=_pairs_from_json(data["owners"]),
            active=_pairs_from_json(data["active"]),
            replay_floors={
                (_integer(agent), FrameType[str(kind).upper()]): _integer(sequence)
                for agent, kind, sequence in data["replayFloors"]
            },
        )
    except StateError:
        raise
    except (ValueError, KeyError, TypeError) as error:
        raise StateError(f"malformed proxy state file: {error!r}") from error


def _pairs_to_json(pairs: dict[int, Pair]) -> dict[str, list[Any]]:
    return {str(agent): [pair.controller, pair.generation] for agent, pair in sorted(pairs.items())}


def _pairs_from_json(data: Any) -> dict[int, Pair]:
    if not isinstance(data, dict):
        raise StateError("owners/active must be objects of agent -> [controller, generation]")
    pairs = {}
    for agent, (controller, generation) in data.items():
        if not isinstance(controller, str):
            raise StateError(f"agent {agent}: controller must be a string")
        pairs[_integer(agent)] = Pair(controller, _integer(generation))
    return pairs


def _integer(value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int | str):
        raise StateError(f"expected an integer, got {value!r}")
    number = int(value)
    if number < 0:
        raise StateError(f"expected a non-negative integer, got {number}")
    return number


def _optional(value: Any, kind: type[Any]) -> Any:
    if value is None:
        return None
    if kind is int:
        return _integer(value)
    if not isinstance(value, kind):
        raise StateError(f"expected {kind.__name__} or null, got {value!r}")
    return value

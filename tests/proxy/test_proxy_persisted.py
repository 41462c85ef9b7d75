"""The state a proxy keeps across a restart: capture, JSON, restore (pure core, no files)."""

from __future__ import annotations

import json

import pytest
from proxy_samples import AGENT, ELSEWHERE, KEY, MS, T0, assignment, command, hello, odometry

from udp_proxy.core import CoreConfig, ProxyCore
from udp_proxy.persisted import StateError, capture, from_json, restore, to_json
from udp_proxy.routing import CommandDrop, Pair
from udp_proxy.wire import DropReason, encode


def fresh() -> ProxyCore:
    return ProxyCore(KEY, CoreConfig(fleet="demo"))


def answer(core: ProxyCore, sequence: int, controller: str, generation: int) -> object:
    """Send odometry ``sequence`` from AGENT and route a command of ``controller`` to it."""
    sent = T0 + sequence * MS
    core.on_datagram(encode(odometry(sequence, sent), KEY), AGENT, sent + MS)
    out = core.on_command(1, command(controller, generation, sent), sent + 2 * MS)
    return out if isinstance(out, CommandDrop) else out.pair


def migrating_core() -> ProxyCore:
    """Agent 1 commanded by cnmpc-1 (gen 1); the assignment now gives it to cnmpc-2 (gen 2)."""
    core = fresh()
    core.on_datagram(encode(hello(1), KEY), AGENT, T0)
    core.on_assignment(assignment(1, {"cnmpc-1": ([1], 1)}))
    assert answer(core, 2, "cnmpc-1", 1) == Pair("cnmpc-1", 1)
    core.on_assignment(assignment(2, {"cnmpc-2": ([1], 2)}))
    return core


def restarted(core: ProxyCore) -> ProxyCore:
    """A fresh core restored from the JSON of ``core``'s state."""
    again = fresh()
    restore(again, from_json(to_json(capture(core, T0))))
    return again


def test_a_restart_keeps_an_agent_in_migration_with_its_old_controller() -> None:
    again = restarted(migrating_core())
    assert again.router.generation == 2
    assert again.router.owners == {1: Pair("cnmpc-2", 2)}
    assert answer(again, 10, "cnmpc-1", 1) == Pair("cnmpc-1", 1), "still the active pair"
    assert answer(again, 11, "cnmpc-2", 2) == Pair("cnmpc-2", 2), "make-before-break switch"
    assert answer(again, 12, "cnmpc-1", 1) == CommandDrop.NOT_OWNER, "never back"


def test_without_the_state_the_old_controller_is_cut_off_at_once() -> None:
    """What the state file prevents: a fresh core takes the latched assignment only."""
    core = fresh()
    core.on_assignment(assignment(2, {"cnmpc-2": ([1], 2)}))
    assert answer(core, 10, "cnmpc-1", 1) == CommandDrop.NOT_OWNER


def test_frames_accepted_before_the_save_are_refused_after_the_restart() -> None:
    core = migrating_core()
    before = [encode(odometry(seq, T0 + seq * MS), KEY) for seq in (3, 4)]
    for datagram in before:
        assert core.on_datagram(datagram, AGENT, T0 + 5 * MS) is not None
    again = restarted(core)
    for datagram in before:
        assert again.on_datagram(datagram, ELSEWHERE, T0 + 6 * MS) is None
    assert again.receiver.counters.as_dict()[DropReason.REPLAYED.value] == 2
    assert again.links == {}, "a replay never teaches a return address"
    assert again.on_datagram(encode(odometry(5, T0 + 5 * MS), KEY), AGENT, T0 + 7 * MS)


def test_an_older_snapshot_is_superseded_never_obeyed() -> None:
    core = migrating_core()
    old = to_json(capture(core, T0))
    assert answer(core, 20, "cnmpc-2", 2) == Pair("cnmpc-2", 2)
    again = fresh()
    restore(again, from_json(old))
    assert answer(again, 21, "cnmpc-2", 2) == Pair("cnmpc-2", 2), "the owner takes over again"
    assert answer(again, 22, "cnmpc-1", 1) == CommandDrop.NOT_OWNER
    assert again.on_assignment(assignment(1, {"cnmpc-1": ([1], 1)})) is False, "stays stale"


def test_a_state_of_another_fleet_is_refused() -> None:
    other = ProxyCore(KEY, CoreConfig(fleet="other"))
    with pytest.raises(StateError, match="fleet 'other'"):
        restore(fresh(), from_json(to_json(capture(other, T0))))


def test_the_json_is_stable_and_names_agents_and_frame_types() -> None:
    data = json.loads(to_json(capture(migrating_core(), T0)))
    assert data["version"] == 1 and data["fleet"] == "demo" and data["generation"] == 2
    assert data["active"] == {"1": ["cnmpc-1", 1]} and data["owners"] == {"1": ["cnmpc-2", 2]}
    assert [1, "odometry", 2] in data["replayFloors"] and [1, "hello", 1] in data["replayFloors"]


GOOD = json.loads(to_json(capture(migrating_core(), T0)))


@pytest.mark.parametrize(
    ("text", "reason"),
    [
        ("", "malformed"),
        ("[]", "not a version-1"),
        (json.dumps({**GOOD, "version": 2}), "not a version-1"),
        (json.dumps({k: v for k, v in GOOD.items() if k != "active"}), "malformed"),
        (json.dumps({**GOOD, "generation": -3}), "non-negative"),
        (json.dumps({**GOOD, "generation": True}), "integer"),
        (json.dumps({**GOOD, "active": {"1": [7, 1]}}), "controller must be a string"),
        (json.dumps({**GOOD, "active": []}), "must be objects"),
        (json.dumps({**GOOD, "replayFloors": [[1, "teleport", 5]]}), "malformed"),
        (json.dumps({**GOOD, "fleet": 5}), "str or null"),
    ],
)
def test_a_malformed_state_file_is_refused_saying_why(text: str, reason: str) -> None:
    with pytest.raises(StateError, match=reason):
        from_json(text)

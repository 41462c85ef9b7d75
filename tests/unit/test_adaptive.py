"""The adaptive scheduling policy on a stepped clock: when it acts, what, and when it does not."""

from __future__ import annotations

from dataclasses import replace

import pytest

from cnmpc_fleet.spec.model import AdaptiveSpec, FleetSpec
from fleet_operator.adaptive import (
    AdaptivePolicy,
    AdaptiveState,
    ControllerView,
    Sample,
    adapted_condition_fields,
    effective_spec,
)

SPEC = FleetSpec(agents=10, agent_max=7, adaptive=AdaptiveSpec(enabled=True))
TS = SPEC.nmpc.sampling_time
OVER, MIDDLE, IDLE = 0.9 * TS, 0.4 * TS, 0.1 * TS


def view(agents: int = 5, room: int | None = 4000, generation: int = 1) -> ControllerView:
    return ControllerView(generation, agents, 1200, room)


def run(
    policy: AdaptivePolicy,
    state: AdaptiveState,
    p95: dict[str, float],
    views: dict[str, ControllerView],
    start: float,
    seconds: int,
    spec: FleetSpec = SPEC,
) -> tuple[AdaptiveState, list[tuple[float, str, str]]]:
    """Feed one sample per controller per second and decide each second."""
    seen = []
    a = spec.adaptive
    for tick in range(seconds):
        now = start + tick
        for name, value in p95.items():
            sample = Sample(name, views[name].generation, value, now)
            policy.observe(sample, a.threshold * TS, a.release * TS)
        state, decisions = policy.decide(spec, state, views, now)
        seen += [(d.time, d.kind, d.controller) for d in decisions]
    return state, seen


def test_an_overload_that_lasts_the_window_raises_that_controllers_cpu_once_per_window() -> None:
    views = {"cnmpc-1": view(), "cnmpc-2": view()}
    policy = AdaptivePolicy()
    state, seen = run(policy, AdaptiveState(), {"cnmpc-1": OVER, "cnmpc-2": IDLE}, views, 0, 3)
    assert seen == []
    state, seen = run(policy, state, {"cnmpc-1": OVER, "cnmpc-2": IDLE}, views, 3, 4)
    assert seen == [(3.0, "RaiseCpu", "cnmpc-1")]
    assert dict(state.boosts) == {"cnmpc-1": 500}
    state, seen = run(policy, state, {"cnmpc-1": OVER, "cnmpc-2": IDLE}, views, 7, 4)
    assert [kind for _, kind, _ in seen] == ["RaiseCpu"]
    assert seen[0][0] >= 3.0 + SPEC.adaptive.window
    assert dict(state.boosts) == {"cnmpc-1": 1000}
    status, reason, message = adapted_condition_fields(state)
    assert (status, reason) == (True, "RaiseCpu") and "cnmpc-1 +1000m" in message


def test_no_room_on_the_node_lowers_agent_max_below_the_overloaded_controllers_count() -> None:
    views = {"cnmpc-1": view(agents=5, room=100), "cnmpc-2": view(agents=5)}
    state, seen = run(AdaptivePolicy(), AdaptiveState(), {"cnmpc-1": OVER}, views, 0, 5)
    assert [kind for _, kind, _ in seen] == ["LowerAgentMax"]
    assert state.agent_max == 4 and not state.boosts
    assert effective_spec(SPEC, state).agent_max == 4
    assert effective_spec(replace(SPEC, adaptive=AdaptiveSpec()), state).agent_max == 7


def test_the_cpu_cap_counts_as_no_room() -> None:
    views = {"cnmpc-1": ControllerView(1, 5, 15800, 9000)}
    _, seen = run(AdaptivePolicy(), AdaptiveState(), {"cnmpc-1": OVER}, views, 0, 5)
    assert [kind for _, kind, _ in seen] == ["LowerAgentMax"]


def test_a_p95_between_the_thresholds_changes_nothing_either_way() -> None:
    views = {"cnmpc-1": view()}
    state = AdaptiveState(boosts={"cnmpc-1": 500}, agent_max=5)
    after, seen = run(AdaptivePolicy(), state, {"cnmpc-1": MIDDLE}, views, 0, 120)
    assert seen == [] and after.boosts == state.boosts and after.agent_max == 5


def test_alternating_over_and_under_never_fills_a_window() -> None:
    views = {"cnmpc-1": view()}
    policy, state, seen = AdaptivePolicy(), AdaptiveState(), []
    for second in range(60):
        state, step = run(
            policy, state, {"cnmpc-1": OVER if second % 2 else MIDDLE}, views, second, 1
        )
        seen += step
    assert seen == []


def test_idle_for_the_release_window_gives_cpu_back_then_restores_agent_max() -> None:
    views = {"cnmpc-1": view(), "cnmpc-2": view()}
    state = AdaptiveState(boosts={"cnmpc-1": 500}, agent_max=5)
    idle = {"cnmpc-1": IDLE, "cnmpc-2": IDLE}
    window = int(SPEC.adaptive.release_window)
    state, seen = run(AdaptivePolicy(), state, idle, views, 0, 3 * window + 3)
    kinds = [kind for _, kind, _ in seen]
    assert kinds[:2] == ["ReleaseCpu", "RestoreAgentMax"]
    assert seen[0][0] >= window
    assert not state.boosts and state.agent_max is None


def test_samples_of_a_replaced_generation_or_gone_stale_count_for_nothing() -> None:
    views = {"cnmpc-1": view(generation=2)}
    policy = AdaptivePolicy()
    a = SPEC.adaptive
    for second in range(10):
        policy.observe(Sample("cnmpc-1", 1, OVER, second), a.threshold * TS, a.release * TS)
        assert policy.decide(SPEC, AdaptiveState(), views, second)[1] == []
    views = {"cnmpc-1": view()}
    for second in range(10):
        policy.observe(Sample("cnmpc-1", 1, OVER, second), a.threshold * TS, a.release * TS)
    assert policy.decide(SPEC, AdaptiveState(), views, 30.0)[1] == []


def test_disabled_gives_everything_back_and_decides_nothing() -> None:
    spec = replace(SPEC, adaptive=AdaptiveSpec(enabled=False))
    state = AdaptiveState(boosts={"cnmpc-1": 500}, agent_max=3)
    after, seen = run(AdaptivePolicy(), state, {"cnmpc-1": OVER}, {"cnmpc-1": view()}, 0, 10, spec)
    assert seen == [] and not after.boosts and after.agent_max is None
    assert adapted_condition_fields(after)[0] is False


@pytest.mark.parametrize(
    "block",
    [None, "x", {"cpuBoostMillicores": {"a": "many"}}, {"decisions": [{"time": 1}]}],
)
def test_a_malformed_status_block_reads_as_no_adaptation(block: object) -> None:
    assert AdaptiveState.from_status({"adaptive": block}) == AdaptiveState()


def test_the_status_block_round_trips() -> None:
    views = {"cnmpc-1": view()}
    state, _ = run(AdaptivePolicy(), AdaptiveState(), {"cnmpc-1": OVER}, views, 0, 5)
    assert AdaptiveState.from_status({"adaptive": state.as_status()}) == state

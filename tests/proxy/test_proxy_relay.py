"""The loop through a relay that impairs the link: estimates match what was injected, and the
failsafe holds and lands on a cut, then recovers.

Delays are wall-clock by nature, so the impaired run is paced to the wall clock; its
assertions are lower bounds that hold exactly (the relay never delivers early) and upper
bounds with generous room for a busy machine. The cut is flown in lockstep, on sim time.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator

import pytest
from proxy_cloud import Cloud
from proxy_helpers import RunnerFactory, fly, fly_paced, scrape, wait_until
from proxy_relay import Impairment, Relay

from cnmpc_fleet.spec.model import FailsafeSpec
from sim.failsafe import Mode
from sim.runner import SimConfig, SwarmRunner
from udp_proxy.link_state import Address, LinkWindows

pytestmark = [pytest.mark.dds, pytest.mark.slow]

TICK = 1.0 / SimConfig().control_rate
UP = Impairment(delay=0.060, jitter=0.002, loss=0.10, duplicate=0.05, reorder=0.10)
DOWN = Impairment(delay=0.015, jitter=0.002, loss=0.10, duplicate=0.05, reorder=0.10)
SLACK = 0.25
"""s: how much later than injected an estimate may be: a bound no busy machine reaches (the
scheduler adds to every measured delay); the estimator's logic is checked by the lower bounds,
by telling the longer uplink from the shorter downlink, and by the round trip's sum."""


@pytest.fixture
def make_relay() -> Iterator[Callable[..., Relay]]:
    """Return ``make_relay(proxy, up, down, seed)``; every relay is closed after the test."""
    relays: list[Relay] = []

    def make(
        proxy: Address, up: Impairment | None = None, down: Impairment | None = None, seed: int = 1
    ) -> Relay:
        relays.append(Relay(proxy, up, down, seed))
        return relays[-1]

    yield make
    for relay in relays:
        relay.close()


def mode_changes(runner: SwarmRunner, agent_id: int = 1) -> list[tuple[float, str]]:
    assert runner.recorder is not None
    return [
        (t, detail)
        for t, agent, kind, detail in runner.recorder.events()
        if agent == agent_id and kind == "mode"
    ]


def test_the_loop_survives_a_bad_link_and_the_estimates_match_it(
    make_cloud: Callable[..., Cloud], make_runner: RunnerFactory, make_relay: Callable[..., Relay]
) -> None:
    cloud = make_cloud(windows=LinkWindows(loss=500, reports=50))
    controller = cloud.controller("cnmpc-1", 1, [1])
    cloud.watch_links(1)
    cloud.assign(1, {"cnmpc-1": ([1], 1)})
    relay = make_relay(cloud.address, UP, DOWN, seed=7)
    runner = make_runner(relay.address)
    cloud.connect(runner)

    fly_paced(runner, 14.0)
    target = controller.targets[1]
    assert math.dist(runner.swarm.state().positions[0], target) < 0.10
    assert [detail for _, detail in mode_changes(runner)] == ["disarmed->nominal"]

    published = len(cloud.links)
    wait_until(lambda: len(cloud.links) > published, "a LinkState after the flight")
    link = cloud.links[-1]
    assert UP.delay <= link.uplink_delay <= UP.delay + UP.jitter + SLACK
    assert DOWN.delay <= link.downlink_delay <= DOWN.delay + DOWN.jitter + SLACK
    assert link.uplink_delay > link.downlink_delay, "the two directions are told apart"
    both = UP.delay + DOWN.delay
    assert both <= link.round_trip <= both + UP.jitter + DOWN.jitter + 2 * SLACK
    assert link.loss_up == pytest.approx(UP.loss, abs=0.05)
    assert link.loss_down == pytest.approx(DOWN.loss, abs=0.05)

    duplicated = relay.up.counts["duplicated"]
    assert duplicated > 10 and relay.up.counts["reordered"] > 10
    wait_until(
        lambda: _replays(scrape(cloud.metrics)) == duplicated,
        "every duplicated uplink frame to be dropped as a replay",
    )
    assert 0 < runner.drops[1].replayed <= relay.down.counts["duplicated"]


def _replays(metrics: dict[str, float]) -> float:
    return sum(
        metrics[f'fleet_proxy_frames_dropped_total{{reason="{reason}"}}']
        for reason in ("replayed", "too_old")
    )


def test_on_a_cut_the_agent_holds_then_lands_and_recovers_when_the_link_returns(
    make_cloud: Callable[..., Cloud], make_runner: RunnerFactory, make_relay: Callable[..., Relay]
) -> None:
    spec = FailsafeSpec(hold_after=0.4, land_after=2.5, descent_rate=0.6)
    cloud = make_cloud(failsafe=spec)  # the Fleet's spec.failsafe, given to the proxy only
    cloud.controller("cnmpc-1", 1, [1])
    cloud.assign(1, {"cnmpc-1": ([1], 1)})
    relay = make_relay(cloud.address)
    runner = make_runner(relay.address)
    cloud.connect(runner)
    fly(runner, 4.0)
    agent = runner.agents[1]
    assert agent.mode is Mode.NOMINAL
    assert agent.failsafe.spec == spec, "F4: the proxy's failsafe frames reached the agent"
    assert cloud.proxy.snapshot().links[0].address in relay.upstream_addresses()

    relay.cut()
    fly(runner, 6.0, wait=False)
    last_valid = agent.failsafe.last_valid
    assert last_valid is not None
    changes = mode_changes(runner)
    assert [d for _, d in changes][-3:] == ["nominal->hold", "hold->land", "land->disarmed"]
    hold_time, land_time = changes[-3][0], changes[-2][0]
    assert hold_time - last_valid == pytest.approx(spec.hold_after, abs=TICK + 1e-6)
    assert land_time - last_valid == pytest.approx(spec.land_after, abs=TICK + 1e-6)
    assert runner.swarm.state().positions[0, 2] < 0.03, "on the ground"
    assert relay.up.counts["cut"] > 250 and relay.down.counts["cut"] == 0

    relay.restore()
    fly(runner, 5.0)
    assert mode_changes(runner)[-1][1] == "disarmed->nominal"
    assert runner.swarm.state().positions[0, 2] == pytest.approx(1.0, abs=0.05)

"""The whole loop on loopback: MuJoCo agent -> UDP -> proxy -> DDS -> controller -> back.

Real UDP sockets, real DDS (rclpy on Fast DDS), real MuJoCo; stepped in lockstep (see
proxy_helpers.fly), so every assertion is on simulated time.
"""

from __future__ import annotations

import math
import socket
import time
from collections.abc import Callable

import numpy as np
import pytest
from proxy_cloud import Cloud
from proxy_helpers import RunnerFactory, SteppedLinks, fly, scrape, wait_until

from sim.failsafe import Mode
from udp_proxy.wire import HelloFrame, HelloState, OdometryFrame, encode

pytestmark = [pytest.mark.dds, pytest.mark.slow]


def test_an_agent_hovers_and_moves_under_a_ros_controller(
    make_cloud: Callable[..., Cloud], make_runner: RunnerFactory
) -> None:
    cloud = make_cloud()
    controller = cloud.controller("cnmpc-1", 1, [1])
    cloud.watch_links(1)
    cloud.assign(1, {"cnmpc-1": ([1], 1)})
    runner = make_runner(cloud.address)
    cloud.connect(runner)

    fly(runner, 5.0)
    start = runner.swarm.state().positions[0]
    assert start[2] == pytest.approx(1.0, abs=0.05), "took off to 1 m"
    controller.targets[1] = (start[0] + 1.0, start[1] + 0.5, 1.2)
    fly(runner, 6.0)
    assert math.dist(runner.swarm.state().positions[0], controller.targets[1]) < 0.05
    assert runner.agents[1].mode is Mode.NOMINAL

    metrics = scrape(cloud.metrics)
    commands = runner.recorder.arrays()["commands"] if runner.recorder else np.empty((0, 10))
    assert len(commands) >= 11 * 50 - 2, "every odometry answered"
    # a command answering odometry over maxCommandAge old on arrival (the first ones, while
    # DDS discovery completes on a busy host) arrives and is counted, but is not flown
    stale = runner.agents[1].stats.stale_answer
    assert stale <= 10
    forwarded = metrics['fleet_proxy_commands_forwarded_total{controller="cnmpc-1"}']
    assert forwarded == len(commands) + stale
    assert metrics['fleet_proxy_frames_accepted_total{type="odometry"}'] >= 11 * 50
    assert metrics['fleet_proxy_agent_loss_up_ratio{agent="1"}'] == 0.0
    assert metrics['fleet_proxy_agent_loss_down_ratio{agent="1"}'] == 0.0
    wait_until(
        lambda: bool(cloud.links) and cloud.links[-1].packets_down == forwarded,
        "a LinkState on /uav1/link counting every command",
    )
    link = cloud.links[-1]
    assert 0.0 <= link.uplink_delay < 1.0 and 0.0 <= link.round_trip < 1.0
    assert 0.0 <= link.downlink_delay < 1.0
    assert (link.loss_up, link.loss_down) == (0.0, 0.0)
    assert link.packets_up >= 11 * (50 + 5)


class Attacker:
    """A third socket aiming forged, corrupted and replayed frames at the proxy."""

    def __init__(self, target: tuple[str, int], captured: list[bytes]) -> None:
        self.target = target
        self.captured = captured
        self.socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.socket.bind(("127.0.0.1", 0))
        self.socket.setblocking(False)
        self.sent = {"forged": 0, "corrupted": 0, "replayed": 0, "garbage": 0}

    def attack(self, step: int) -> None:
        now = time.time_ns()
        forged_odometry = OdometryFrame(
            1, 10**18 + step, now, (5.0, 5.0, 5.0), (0.0,) * 3, (1.0, 0.0, 0.0, 0.0), (0.0,) * 3
        )
        forged_hello = HelloFrame(1, 10**18 + step, now, HelloState.LEAVE)
        for frame in (forged_odometry, forged_hello):
            self._send("forged", encode(frame, bytes(range(200, 232))))
        corrupted = bytearray(self.captured[-1])
        corrupted[24 + step % (len(corrupted) - 40)] ^= 0x10  # payload: only the tag can tell
        self._send("corrupted", bytes(corrupted))
        self._send("replayed", self.captured[step % len(self.captured)])
        self._send("garbage", bytes(step % 48))  # shorter than any frame

    def _send(self, kind: str, datagram: bytes) -> None:
        self.socket.sendto(datagram, self.target)
        self.sent[kind] += 1

    def received_anything(self) -> bool:
        try:
            self.socket.recv(2048)
        except BlockingIOError:
            return False
        return True


def test_forged_corrupted_and_replayed_frames_are_counted_and_move_nothing(
    make_cloud: Callable[..., Cloud], make_runner: RunnerFactory
) -> None:
    cloud = make_cloud()
    controller = cloud.controller("cnmpc-1", 1, [1])
    cloud.assign(1, {"cnmpc-1": ([1], 1)})
    runner = make_runner(cloud.address)
    cloud.connect(runner)
    fly(runner, 3.0)
    links = runner.links
    assert isinstance(links, SteppedLinks)
    agent_address = links.address(1)
    hover = runner.swarm.state().positions[0].copy()
    attacker = Attacker(cloud.address, list(links.sent[1]))
    before = scrape(cloud.metrics)

    def attack() -> None:
        step = round(runner.time * runner.config.physics_rate)
        if step % 10 == 5:
            attacker.attack(step)

    fly(runner, 4.0, each_step=attack)
    wait_until(
        lambda: (
            scrape(cloud.metrics)["fleet_proxy_datagrams_received_total"]
            >= before["fleet_proxy_datagrams_received_total"] + sum(attacker.sent.values()) + 200
        ),
        "the attack to be received",
    )
    after = scrape(cloud.metrics)

    def dropped(reason: str) -> float:
        name = f'fleet_proxy_frames_dropped_total{{reason="{reason}"}}'
        return after[name] - before[name]

    sent = attacker.sent
    # the attacker's one socket may outrun its source budget (the sim runs faster than real
    # time): what it sends beyond is dropped as rate_limited before any other check
    limited = dropped("rate_limited")
    assert dropped("bad_tag") <= sent["forged"] + sent["corrupted"]
    assert dropped("replayed") + dropped("too_old") <= sent["replayed"]
    assert dropped("wrong_length") <= sent["garbage"]
    counted = sum(dropped(r) for r in ("bad_tag", "replayed", "too_old", "wrong_length"))
    assert counted + limited == sum(sent.values()), "every hostile datagram is counted once"
    snapshot = cloud.proxy.snapshot()
    assert snapshot.links[0].address == agent_address, "the return address never moved"
    assert not attacker.received_anything(), "no command was redirected to the attacker"
    assert runner.agents[1].mode is Mode.NOMINAL
    assert math.dist(runner.swarm.state().positions[0], hover) < 0.05
    assert max(p[0] for p in controller.positions[1]) < 2.5, "no forged odometry published"


def test_migration_switches_on_the_new_owners_first_command_and_never_back(
    make_cloud: Callable[..., Cloud], make_runner: RunnerFactory
) -> None:
    cloud = make_cloud()
    old = cloud.controller("cnmpc-1", 1, [1])
    new = cloud.controller("cnmpc-2", 2, [1], paused=True)
    cloud.assign(1, {"cnmpc-1": ([1], 1)})
    runner = make_runner(cloud.address)
    cloud.connect(runner)
    fly(runner, 4.0)
    hover = runner.swarm.state().positions[0].copy()

    cloud.assign(2, {"cnmpc-1": ([], 2), "cnmpc-2": ([1], 2)})
    fly(runner, 2.0)
    agent = runner.agents[1]
    assert agent.command is not None and agent.command.controller_id == "cnmpc-1"
    assert cloud.proxy.snapshot().active[1].controller == "cnmpc-1", "kept during migration"

    new.targets[1] = (hover[0] + 0.5, hover[1], 1.3)
    new.paused = False
    fly(runner, 5.0)
    assert agent.command is not None and agent.command.controller_id == "cnmpc-2"
    assert math.dist(runner.swarm.state().positions[0], new.targets[1]) < 0.05
    assert agent.mode is Mode.NOMINAL and agent.stats.stale_generation == 0

    assert runner.recorder is not None
    flight = runner.recorder.arrays()
    generations = flight["commands"][:, list(flight["command_columns"]).index("generation")]
    switch = int(np.argmax(generations == 2))
    assert switch > 0 and np.all(generations[:switch] == 1) and np.all(generations[switch:] == 2)
    forwarded = 'fleet_proxy_commands_forwarded_total{controller="cnmpc-1"}'
    not_owner = 'fleet_proxy_commands_dropped_total{reason="not_owner"}'
    wait_until(
        lambda: (
            sum(scrape(cloud.metrics)[name] for name in (forwarded, not_owner)) == old.published[1]
        ),
        "every command of cnmpc-1 to be forwarded or dropped",
    )
    metrics = scrape(cloud.metrics)
    assert metrics[forwarded] == switch, "cnmpc-1 forwarded until the switch, never after"
    assert metrics[not_owner] > 0
    assert metrics['fleet_proxy_agent_active_generation{agent="1",controller="cnmpc-2"}'] == 2
    altitude = flight["positions"][:, 0, 2]
    assert np.nanmax(np.abs(np.diff(altitude))) < 0.01, "no jump at the switch"

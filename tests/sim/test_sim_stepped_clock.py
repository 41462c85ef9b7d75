"""The stepped clock: the physics wait for each control tick's commands, stamps are sim time.

A cloud inside the links answers every odometry frame on the control grid with an altitude
controller computed from that frame, after a number of polls (its speed). The flight must
not depend on that speed: a slow cloud gives the very same trajectory as a fast one.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pytest

from cnmpc_fleet.spec.model import GRAVITY
from sim.failsafe import Mode
from sim.links import MemoryLinks
from sim.runner import SimConfig, SimConfigError, SwarmRunner
from udp_proxy.wire import CommandFrame, OdometryFrame, ReplayWindow, decode, encode

PERIOD = 0.1
PERIOD_NS = round(PERIOD * 1e9)


@dataclass
class SlowCloud(MemoryLinks):
    """Links whose far end answers each on-grid odometry frame ``polls`` polls later."""

    key: bytes = b""
    polls: int = 0
    answering: bool = True
    stamps: list[int] = field(default_factory=list)
    pending: list[tuple[int, bytes]] = field(default_factory=list)
    wait: int = 0
    sequence: int = 0

    def receive(self) -> list[tuple[int, bytes]]:
        for agent_id, datagram in self.take_sent():
            frame = decode(datagram, self.key, ReplayWindow())
            if isinstance(frame, OdometryFrame):
                self.stamps.append(frame.sent_ns)
                if frame.sent_ns % PERIOD_NS == 0 and self.answering:
                    self.wait = self.polls if self.sequence else 0  # the first one arms it
                    self.pending.append((agent_id, self._answer(frame)))
        if self.pending and self.wait <= 0:
            for agent_id, datagram in self.pending:
                self.deliver(agent_id, datagram)
            self.pending = []
        self.wait -= 1
        return super().receive()

    def _answer(self, odometry: OdometryFrame) -> bytes:
        """Climb to 1 m: thrust from the height and climb rate the frame reports."""
        self.sequence += 1
        z, vz = odometry.position[2], odometry.velocity[2]
        thrust = GRAVITY + 4.0 * (1.0 - z) - 2.5 * vz
        frame = CommandFrame(
            odometry.agent_id,
            self.sequence,
            odometry.sent_ns,
            0.0,
            0.0,
            0.0,
            thrust,
            odometry.sequence,
            odometry.sent_ns,
            odometry.sent_ns,
            1,
            "t",
        )
        return encode(frame, self.key)


def fly(key: bytes, polls: int, seconds: float = 2.0, timeout: float = 60.0) -> SwarmRunner:
    links = SlowCloud(key=key, polls=polls)
    config = SimConfig(cloud_period=PERIOD, cloud_timeout=timeout)
    runner = SwarmRunner(config, [1], links, key)
    runner.run_for(seconds)
    return runner


def test_a_slow_cloud_flies_the_same_trajectory_as_a_fast_one(key: bytes) -> None:
    fast, slow = fly(key, polls=1), fly(key, polls=40)
    for runner in (fast, slow):
        assert runner.agents[1].mode is Mode.NOMINAL
        assert runner.lockstep.timeouts == 0
        assert runner.lockstep.waits == runner.lockstep.ticks >= 19
    assert slow.lockstep.wall_seconds > fast.lockstep.wall_seconds
    fast_state, slow_state = fast.swarm.state(), slow.swarm.state()
    assert fast_state.positions[0, 2] > 0.5, "it climbed"
    np.testing.assert_array_equal(fast_state.positions, slow_state.positions)
    np.testing.assert_array_equal(fast_state.velocities, slow_state.velocities)


def test_frames_are_stamped_with_the_simulation_clock(key: bytes) -> None:
    runner = fly(key, polls=1, seconds=0.5)
    links = runner.links
    assert isinstance(links, SlowCloud)
    step_ns = round(1e9 / runner.config.physics_rate)
    every = round(runner.config.physics_rate / runner.config.odometry_rate)
    assert links.stamps[:5] == [k * every * step_ns for k in range(5)]


def test_a_cloud_that_stops_answering_lets_the_failsafe_act_after_the_timeout(
    key: bytes,
) -> None:
    runner = fly(key, polls=1, seconds=1.0, timeout=0.01)
    links = runner.links
    assert isinstance(links, SlowCloud)
    links.answering = False
    runner.run_for(1.0)
    assert runner.lockstep.timeouts >= 1
    assert runner.agents[1].mode in (Mode.HOLD, Mode.LAND)


@pytest.mark.parametrize("period", [0.03, -0.1, 11.0])
def test_a_cloud_period_off_the_odometry_grid_is_refused(period: float) -> None:
    with pytest.raises(SimConfigError, match="cloud_period"):
        SimConfig(cloud_period=period).validate()

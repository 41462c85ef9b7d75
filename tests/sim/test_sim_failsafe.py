"""The failsafe state machine and the agent's command arbitration, without sockets."""

from __future__ import annotations

import time

import pytest

from cnmpc_fleet.spec.model import FailsafeSpec
from sim.agent import Agent, AgentState
from sim.failsafe import Failsafe, Mode, Transition
from udp_proxy.wire import CommandFrame, FailsafeFrame, HelloState, Receiver, encode

AIR = (1.0, 2.0, 1.0)


def test_starts_disarmed_and_stays_so_without_commands() -> None:
    failsafe = Failsafe()
    assert failsafe.update(100.0, AIR) == []
    assert failsafe.mode is Mode.DISARMED


def test_hold_then_land_then_disarm_on_the_spec_timings() -> None:
    spec = FailsafeSpec()
    failsafe = Failsafe(spec)
    assert failsafe.on_valid_command(10.0) == Transition(10.0, Mode.DISARMED, Mode.NOMINAL)
    assert failsafe.update(10.0 + spec.hold_after - 1e-6, AIR) == []
    assert failsafe.update(10.0 + spec.hold_after, AIR) == [
        Transition(10.0 + spec.hold_after, Mode.NOMINAL, Mode.HOLD)
    ]
    assert failsafe.hold_point == AIR
    assert failsafe.update(10.0 + spec.land_after - 1e-6, (1.1, 2.0, 1.0)) == []
    assert failsafe.update(10.0 + spec.land_after, AIR)[0].mode is Mode.LAND
    assert failsafe.update(15.0, (1.0, 2.0, 0.5)) == []
    assert failsafe.update(15.5, (1.0, 2.0, 0.03)) == [Transition(15.5, Mode.LAND, Mode.DISARMED)]


@pytest.mark.parametrize("mode_after", [0.7, 3.5], ids=["from-hold", "from-land"])
def test_a_valid_command_returns_to_nominal(mode_after: float) -> None:
    failsafe = Failsafe()
    failsafe.on_valid_command(0.0)
    failsafe.update(mode_after, AIR)
    assert failsafe.mode in (Mode.HOLD, Mode.LAND)
    transition = failsafe.on_valid_command(mode_after + 0.01)
    assert transition is not None and transition.mode is Mode.NOMINAL
    assert failsafe.update(mode_after + 0.4, AIR) == []


def test_a_long_gap_goes_through_hold_and_land_at_once() -> None:
    failsafe = Failsafe()
    failsafe.on_valid_command(0.0)
    assert [t.mode for t in failsafe.update(10.0, AIR)] == [Mode.HOLD, Mode.LAND]


SESSION_ECHO = 5_000_000
"""First sequence of the agent `joined` makes (its clock reads SESSION_ECHO microseconds)."""


def joined(key: bytes) -> Agent:
    """Return agent 1 after its hello, so commands may answer sequence SESSION_ECHO."""
    agent = Agent(1, key, clock_ns=lambda: SESSION_ECHO * 1000)
    agent.hello(HelloState.JOIN)
    return agent


def command(
    key: bytes, sequence: int, generation: int = 1, agent_id: int = 1, echo: int = SESSION_ECHO
) -> bytes:
    """Return a command frame that answers the agent's frame number ``echo``."""
    now = time.time_ns()
    frame = CommandFrame(
        agent_id, sequence, now, 0.1, 0.0, 0.0, 9.81, echo, now, now, generation, "c"
    )
    return encode(frame, key)


def test_only_verified_new_commands_reset_the_agent_failsafe(key: bytes) -> None:
    agent = joined(key)
    applied, transition = agent.receive(command(key, 10), now=1.0)
    assert applied is not None and transition is not None and agent.mode is Mode.NOMINAL
    rejected = [
        command(bytes(32), 11),
        command(key, 10),
        command(key, 12, agent_id=2),
        command(key, 11)[:-1],
    ]
    for datagram in rejected:
        assert agent.receive(datagram, now=1.4) == (None, None)
    assert agent.failsafe.last_valid == 1.0
    counters = agent.receiver.counters
    assert (counters.bad_tag, counters.replayed, counters.wrong_agent, counters.wrong_length) == (
        1,
        1,
        1,
        1,
    )
    assert agent.update(1.5, AIR)[0].mode is Mode.HOLD


def test_reordered_and_stale_generation_commands_are_not_flown(key: bytes) -> None:
    agent = joined(key)
    agent.receive(command(key, 20, generation=2), now=0.0)
    assert agent.receive(command(key, 19, generation=2), now=0.1)[0] is None
    assert agent.receive(command(key, 21, generation=1), now=0.2)[0] is None
    assert (agent.stats.superseded, agent.stats.stale_generation) == (1, 1)
    assert agent.failsafe.last_valid == 0.0
    applied, _ = agent.receive(command(key, 22, generation=3), now=0.3)
    assert applied is not None and applied.frame.generation == 3


def test_commands_from_before_the_agent_joined_are_not_flown(key: bytes) -> None:
    agent = joined(key)
    for echo in (SESSION_ECHO - 1, SESSION_ECHO + 1, 0):
        assert agent.receive(command(key, 100 + echo % 7, echo=echo), now=0.0) == (None, None)
    assert agent.stats.stale_echo == 3 and agent.mode is Mode.DISARMED


def test_setpoint_by_mode(key: bytes) -> None:
    agent = joined(key)
    assert agent.setpoint(AIR, (0.0, 0.0, 0.0), 0.0) is None, "disarmed: motors off"
    agent.receive(command(key, 1), now=0.0)
    nominal = agent.setpoint(AIR, (0.0, 0.0, 0.0), 0.0)
    assert nominal is not None and nominal.roll == pytest.approx(0.1)
    agent.update(0.6, AIR)
    hold = agent.setpoint((1.2, 2.0, 1.0), (0.0, 0.0, 0.0), 0.0)
    assert hold is not None and hold.pitch < 0.0, "HOLD steers back to the hold point"
    agent.update(3.1, AIR)
    land = agent.setpoint(AIR, (0.0, 0.0, 0.0), 0.0)
    assert land is not None and land.thrust < 9.81, "LAND starts the descent"


def test_commands_answering_old_odometry_trip_the_failsafe_like_silence(key: bytes) -> None:
    """F4: with the uplink dead the cloud keeps answering the last odometry it got; those
    answers grow old on the agent's own clock and stop counting as valid after
    ``max_command_age``, so the agent holds as it would on a dead downlink."""
    clock = {"ns": SESSION_ECHO * 1000}
    agent = Agent(1, key, clock_ns=lambda: clock["ns"])
    agent.hello(HelloState.JOIN)
    odometry_sent = clock["ns"]
    spec = agent.failsafe.spec
    for step in range(100):  # 2 s of commands at 50 Hz, all answering the same odometry
        now = step * 0.02
        clock["ns"] = odometry_sent + int(now * 1e9) + 5_000_000
        frame = CommandFrame(
            1, 10 + step, clock["ns"], 0.0, 0.0, 0.0, 9.81, SESSION_ECHO, odometry_sent,
            odometry_sent, 1, "c",
        )  # fmt: skip
        agent.receive(encode(frame, key), now=now)
        agent.update(now, AIR)
    assert agent.failsafe.last_valid is not None
    assert agent.failsafe.last_valid <= spec.max_command_age
    assert agent.mode is Mode.LAND or agent.mode is Mode.HOLD
    assert agent.stats.stale_answer > 80
    assert agent.command is not None and agent.command.sequence == 109, "the newest is kept"


def test_a_stale_answer_replaces_the_older_command_in_normal_flight(key: bytes) -> None:
    """F8: an answer a little older than ``max_command_age`` (a 200 ms round trip on a busy
    host) still answers newer odometry than the command being flown, so the agent flies it
    rather than the older one; only the failsafe clock ignores it."""
    clock = {"ns": SESSION_ECHO * 1000}
    agent = Agent(1, key, clock_ns=lambda: clock["ns"])
    agent.hello(HelloState.JOIN)
    start = clock["ns"]

    def answer(sequence: int, roll: float, age: float, now: float) -> bytes:
        clock["ns"] = start + int(now * 1e9)
        odometry = clock["ns"] - int(age * 1e9)
        frame = CommandFrame(
            1, sequence, clock["ns"], roll, 0.0, 0.0, 9.81, SESSION_ECHO, odometry,
            odometry, 1, "c",
        )  # fmt: skip
        return encode(frame, key)

    fresh, armed = agent.receive(answer(1, 0.1, 0.2, 0.0), now=0.0)
    assert fresh is not None and armed is not None and agent.mode is Mode.NOMINAL
    stale, none = agent.receive(answer(2, 0.2, 0.32, 0.1), now=0.1)
    assert stale is not None and none is None
    flown = agent.setpoint(AIR, (0.0, 0.0, 0.0), 0.0)
    assert flown is not None and flown.roll == pytest.approx(0.2), "the newer answer flies"
    assert agent.update(0.49, AIR) == [] and agent.mode is Mode.NOMINAL
    agent.update(0.51, AIR)
    assert agent.mode is Mode.HOLD, "only valid commands put off the failsafe"


def test_the_proxy_failsafe_frame_sets_the_agent_failsafe(key: bytes) -> None:
    agent = joined(key)
    frame = FailsafeFrame(1, 3, time.time_ns(), 0.2, 1.0, 1.0, 0.1)
    assert agent.receive(encode(frame, key), now=0.0) == (None, None)
    assert agent.failsafe.spec == FailsafeSpec(
        hold_after=0.2, land_after=1.0, descent_rate=1.0, max_command_age=0.1
    )
    bad = FailsafeFrame(1, 4, time.time_ns(), 2.0, 1.0, 1.0, 0.1)  # hold after land
    agent.receive(encode(bad, key), now=0.0)
    assert agent.receiver.counters.out_of_bounds == 1
    assert agent.failsafe.spec.hold_after == 0.2


def test_answers_are_aged_on_the_failsafe_clock_when_the_agent_noted_the_send(key: bytes) -> None:
    """A simulation whose clock waits for the cloud ages answers in sim time, not wall time."""
    agent = Agent(1, key)
    state = AgentState(AIR, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    sent = Receiver(key).accept(agent.odometry(state, now=10.0))
    assert sent is not None
    long_ago = time.time_ns() - 5_000_000_000  # 5 s of wall time: stale by the wall clock

    def answer(sequence: int) -> bytes:
        frame = CommandFrame(
            1, sequence, long_ago, 0.0, 0.0, 0.0, 9.81, sent.sequence, long_ago, long_ago, 1, "c"
        )
        return encode(frame, key)

    assert agent.receive(answer(1), now=10.1)[0] is not None, "0.1 s of sim time: fresh"
    flown, transition = agent.receive(answer(2), now=10.5)
    assert flown is not None and transition is None, "0.5 s of sim time: stale, flown"
    assert agent.stats.stale_answer == 1
    assert agent.failsafe.last_valid == pytest.approx(10.1), "a stale answer is not valid"

"""Hot-standby controller instances at the proxy's pure core (``spec.replicas > 1``).

Two instances of ``cnmpc-1`` (``cnmpc-1#a``, ``cnmpc-1#b``) answer the same odometry; one
drives the agent, the other's newest command is kept and sent the moment the driver has been
silent for ``instance_failover``.
"""

from __future__ import annotations

import dataclasses

from proxy_samples import AGENT, KEY, MS, T0, assignment, command, hello, odometry

from cnmpc_fleet.command_auth import sign
from cnmpc_fleet.contracts import instance_controller_id, instance_id, split_instance
from cnmpc_fleet.ros.fleet_msgs import AttitudeThrustCommand
from udp_proxy.core import CoreConfig, Outgoing, ProxyCore
from udp_proxy.routing import CommandDrop
from udp_proxy.wire import CommandFrame, FrameType, Receiver, encode

COMMAND_KEY = bytes(range(100, 132))
FAILOVER = 150 * MS


def core_with_agent() -> ProxyCore:
    core = ProxyCore(KEY, CoreConfig(fleet="demo", command_key=COMMAND_KEY, instance_failover=0.15))
    core.on_datagram(encode(hello(99), KEY), AGENT, T0)
    core.on_datagram(encode(odometry(100), KEY), AGENT, T0 + 3 * MS)
    core.on_assignment(assignment(1, {"cnmpc-1": ([1], 1), "cnmpc-2": ([], 1)}))
    return core


class Instance:
    """One instance's signed commands, numbered from its own start."""

    def __init__(self, controller: str, instance: str, first_sequence: int) -> None:
        self.controller_id = instance_controller_id(controller, instance)
        self.sequence = first_sequence

    def command(self, thrust: float = 9.81) -> AttitudeThrustCommand:
        self.sequence += 1
        msg = dataclasses.replace(
            command(self.controller_id, thrust=thrust), sequence=self.sequence
        )
        return sign(COMMAND_KEY, msg)


def wire(out: Outgoing | CommandDrop) -> CommandFrame:
    assert isinstance(out, Outgoing), out
    frame = Receiver(KEY, expect=frozenset({FrameType.COMMAND}), agent_id=1).accept(out.datagram)
    assert isinstance(frame, CommandFrame)
    return frame


def test_one_instance_drives_and_the_other_takes_over_when_it_falls_silent() -> None:
    core = core_with_agent()
    a = Instance("cnmpc-1", "a", 1_000_000)  # started later: far higher sequences
    b = Instance("cnmpc-1", "b", 5)
    first = core.on_command(1, a.command(thrust=9.0), T0)
    assert wire(first).controller_id == "cnmpc-1", "the wire names the controller only"
    assert wire(first).thrust == 9.0
    now = T0
    for _ in range(5):  # both answer every 100 ms; a drives, b is kept warm
        now += 100 * MS
        assert isinstance(core.on_command(1, a.command(thrust=9.0), now), Outgoing)
        assert core.on_command(1, b.command(thrust=9.5), now + 30 * MS) is (
            CommandDrop.STANDBY_INSTANCE
        )
        assert core.fail_over(now + 40 * MS) == []
    last_a = now
    # a is SIGKILLed; b's command of +30 ms is the standby, sent once a is silent 150 ms
    assert core.fail_over(last_a + FAILOVER) == []
    (taken,) = core.fail_over(last_a + FAILOVER + 10 * MS)
    assert wire(taken).thrust == 9.5 and taken.pair.controller == "cnmpc-1"
    assert core.fail_over(last_a + FAILOVER + 20 * MS) == [], "sent once"
    assert isinstance(core.on_command(1, b.command(thrust=9.5), last_a + 230 * MS), Outgoing)
    # a comes back (a restarted pod): b drives now, a waits
    assert core.on_command(1, a.command(), last_a + 240 * MS) is CommandDrop.STANDBY_INSTANCE
    snapshot = core.snapshot()
    assert snapshot.stats.instance_failovers == 1
    assert snapshot.stats.dropped[CommandDrop.STANDBY_INSTANCE] == 6
    assert snapshot.stats.forwarded["cnmpc-1"] == 8


def test_a_stale_standby_command_is_never_sent() -> None:
    core = core_with_agent()
    a, b = Instance("cnmpc-1", "a", 100), Instance("cnmpc-1", "b", 200)
    assert isinstance(core.on_command(1, a.command(), T0), Outgoing)
    assert core.on_command(1, b.command(), T0 + 10 * MS) is CommandDrop.STANDBY_INSTANCE
    # both die; b's kept command is older than the failover time when a's silence counts
    assert core.fail_over(T0 + 400 * MS) == []
    # a standby's next command after the driver's silence is sent directly
    assert isinstance(core.on_command(1, b.command(), T0 + 500 * MS), Outgoing)
    assert core.snapshot().stats.instance_failovers == 1


def test_instances_do_not_get_past_routing_or_authentication() -> None:
    core = core_with_agent()
    a = Instance("cnmpc-1", "a", 100)
    assert isinstance(core.on_command(1, a.command(), T0), Outgoing)
    other = Instance("cnmpc-2", "a", 100)  # not the owner, whatever its instance
    assert core.on_command(1, other.command(), T0 + MS) is CommandDrop.NOT_OWNER
    forged = dataclasses.replace(a.command(), controller_id="cnmpc-1#z")  # tag of #a
    assert core.on_command(1, forged, T0 + 2 * MS) is CommandDrop.BAD_SIGNATURE
    replayed = a.command()
    assert isinstance(core.on_command(1, replayed, T0 + 3 * MS), Outgoing)
    assert core.on_command(1, replayed, T0 + 4 * MS) is CommandDrop.REPLAYED


def test_instance_ids() -> None:
    assert instance_id("demo-cnmpc-1-6d4cf56db6-x7k2q") == "x7k2q"
    assert instance_id("b") == "b"
    assert split_instance("cnmpc-1#x7k2q") == ("cnmpc-1", "x7k2q")
    assert split_instance("cnmpc-1") == ("cnmpc-1", "")
    assert instance_controller_id("cnmpc-1", "") == "cnmpc-1"

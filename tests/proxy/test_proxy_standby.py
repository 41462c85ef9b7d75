"""A warm standby proxy takes the port over when the active one is SIGKILLed (issue 13, F6).

Real processes (`python -m udp_proxy.cli`, the standby with ``--standby``) on one fixed UDP
port and one state file, real DDS on loopback for the assignment and the controller, agent 5
sending odometry at 50 Hz. Without a standby a restart leaves the agents without commands for
the new process's start (0.5-0.7 s on a quiet machine, 1.9-2.3 s at load 18): past the 0.5 s
after which an agent holds.
"""

from __future__ import annotations

import socket
import time
from pathlib import Path

import pytest
from proxy_helpers import healthz, scrape, wait_until
from proxy_process import ProxyProcess
from test_proxy_restart import AGENT, FLEET, Agent, Controllers, assignment, cloud  # noqa: F401

from cnmpc_fleet.ros.fleet_msgs import Assignment
from cnmpc_fleet.ros.transport import LATCHED, Transport
from cnmpc_fleet.spec.model import FailsafeSpec
from udp_proxy.core import ProxyCore
from udp_proxy.persisted import ProxyState, restore
from udp_proxy.proxy import known_agents
from udp_proxy.routing import Pair
from udp_proxy.wire.frames import FrameType

pytestmark = [pytest.mark.dds, pytest.mark.slow]


class TimedAgent(Agent):
    """Agent 5, noting when each command arrived (monotonic)."""

    def __init__(self, key: bytes, proxy: tuple[str, int]) -> None:
        super().__init__(key, proxy)
        self.arrivals: list[float] = []
        self.controllers = _Stamping(self.arrivals)


class _Stamping(list[str]):
    def __init__(self, arrivals: list[float]) -> None:
        super().__init__()
        self._arrivals = arrivals

    def append(self, controller: str) -> None:
        self._arrivals.append(time.monotonic())
        super().append(controller)


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def test_a_standby_takes_over_a_killed_proxy_before_any_agent_holds(
    tmp_path: Path,
    key: bytes,
    cloud: tuple[Transport, Controllers],  # noqa: F811
) -> None:
    transport, controllers = cloud
    key_file = tmp_path / "link.key"
    key_file.write_text(key.hex() + "\n")
    key_file.chmod(0o600)
    listen = f"127.0.0.1:{free_udp_port()}"
    flags = ("--state", str(tmp_path / "state.json"), "--state-interval", "0.1")
    flags += ("--listen", listen)
    planner = transport.publisher("/fleet/assignment", Assignment, LATCHED)
    planner.publish(assignment(1, "ctl-a", 1))
    children: list[ProxyProcess] = []
    agent: TimedAgent | None = None
    try:
        active = ProxyProcess(key_file, *flags, fleet=FLEET)
        children.append(active)
        agent = TimedAgent(key, active.udp).start()
        wait_until(lambda: agent is not None and agent.commanded_by("ctl-a"), "commands")
        standby = ProxyProcess(key_file, *flags, "--standby", fleet=FLEET)
        children.append(standby)
        assert any("standing by for udp://" in line for line in standby.log)
        assert healthz(standby.http) == 200, "a waiting standby is healthy"
        wait_until(
            lambda: "agent 5: uav5/* open" in "".join(standby.read_log()),
            "the standby opened agent 5's endpoints from the assignment",
        )
        assert scrape(standby.http)["fleet_proxy_datagrams_received_total"] == 0
        wait_until(
            lambda: (
                controllers._odometry.publisher_count() >= 2
                and controllers._commands.subscription_count() >= 2
            ),
            "DDS discovery of the standby's endpoints by the controller",
        )

        active.kill()
        killed = time.monotonic()
        before = max(t for t in agent.arrivals if t <= killed)
        wait_until(lambda: agent is not None and agent.arrivals[-1] > killed, "commands again")
        first = next(t for t in agent.arrivals if t > killed)
        gap = first - before
        hold_after = FailsafeSpec().hold_after
        assert gap < hold_after, f"commands stopped for {gap:.3f} s: the agent held"
        heard = len(agent.controllers)
        wait_until(lambda: agent is not None and len(agent.controllers) > heard + 20, "more")
        assert set(agent.controllers[heard:]) == {"ctl-a"}
        assert any("standby took over" in line for line in standby.read_log())
        metrics = scrape(standby.http)
        assert metrics["fleet_proxy_datagrams_received_total"] > 20
        assert metrics['fleet_proxy_frames_dropped_total{reason="replayed"}'] == 0
        assert standby.stop() == 0
    finally:
        if agent is not None:
            agent.stop()
        for child in children:
            if child.process.poll() is None:
                child.kill()


def test_a_proxy_knows_its_agents_before_hearing_them() -> None:
    """The agents a (re)started proxy opens endpoints for at once: owned, in migration, or
    heard before the restart; never an id outside the fleet's range."""
    core = ProxyCore(b"k" * 32)
    state = ProxyState(
        fleet=None,
        saved_ns=1,
        generation=3,
        owners={2: Pair("a", 3), 4: Pair("b", 3)},
        active={7: Pair("a", 2)},
        replay_floors={(9, FrameType.ODOMETRY): 100, (4, FrameType.HELLO): 5},
    )
    assert known_agents(core) == []
    restore(core, state)
    assert known_agents(core) == [2, 4, 7, 9]

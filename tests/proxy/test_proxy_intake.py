"""Storm isolation in the kernel (issue 13, F5): real UDP sockets on 127.0.0.1.

An authenticated agent's address gets a connected socket of its own on the proxy's port, so
its datagrams never queue behind a storm's; the main socket (everyone else) is read within a
budget. Without it (the old single socket) the agent's frame would come out after the storm.
"""

from __future__ import annotations

import socket
import time
from collections.abc import Iterator

import pytest

from udp_proxy.intake import MAIN_BATCH, Intake
from udp_proxy.link_state import Address


@pytest.fixture
def main() -> Iterator[socket.socket]:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    yield sock
    sock.close()


def sender() -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    return sock


def address_of(sock: socket.socket) -> Address:
    host, port = sock.getsockname()[:2]
    return str(host), int(port)


def test_an_agent_is_read_before_a_storm_that_came_first(main: socket.socket) -> None:
    intake = Intake(main, isolate=True, unknown_rate=1000.0, unknown_burst=50.0)
    agent, storm = sender(), sender()
    try:
        intake.learn(address_of(agent))
        port = main.getsockname()[:2]
        for n in range(2000):
            storm.sendto(b"storm %d" % n, port)
        agent.sendto(b"odometry", port)
        time.sleep(0.05)
        first = intake.read(1.0)
        assert first[0][:2] == (b"odometry", address_of(agent)), "the agent is read first"
        assert len(first) <= 1 + MAIN_BATCH
        assert first[0][2] > 0, "arrival stamp"
        storm_read = sum(len(intake.read(0.01)) for _ in range(20)) + len(first) - 1
        assert storm_read <= 50 + 1000 * 1.0, "the main socket is read within its budget"
        assert intake.unknown_unread > 0
    finally:
        intake.close()
        agent.close()
        storm.close()


def test_a_forgotten_agent_is_back_on_the_main_socket_and_the_port_stays_exclusive(
    main: socket.socket,
) -> None:
    intake = Intake(main, isolate=True)
    agent = sender()
    try:
        intake.learn(address_of(agent))
        intake.learn(address_of(agent))
        assert len(intake.agents) == 1
        probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        with pytest.raises(OSError):
            probe.bind(main.getsockname()[:2])  # a second proxy (a standby) still waits
        probe.close()
        intake.forget(address_of(agent))
        agent.sendto(b"hello again", main.getsockname()[:2])
        deadline = time.monotonic() + 5
        got: list[bytes] = []
        while not got and time.monotonic() < deadline:
            got = [data for data, _, _ in intake.read(0.1)]
        assert got == [b"hello again"]
    finally:
        intake.close()
        agent.close()


def test_an_unreachable_agent_does_not_break_the_reads(main: socket.socket) -> None:
    """A command to an agent whose port closed comes back as ICMP on its connected socket."""
    intake = Intake(main, isolate=True)
    gone = sender()
    address = address_of(gone)
    gone.close()
    try:
        intake.learn(address)
        main.sendto(b"command", address)
        time.sleep(0.05)
        assert intake.read(0.05) == []
        live = sender()
        intake.learn(address_of(live))
        live.sendto(b"odometry", main.getsockname()[:2])
        assert [d for d, _, _ in intake.read(1.0)] == [b"odometry"]
        live.close()
    finally:
        intake.close()

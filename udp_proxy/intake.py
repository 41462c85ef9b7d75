"""Where the proxy's receive thread reads datagrams: storm isolation in the kernel (issue 13, F5).

One UDP socket per known agent address, bound to the proxy's port and *connected* to that
address, beside the main (unconnected) socket: Linux delivers a datagram to the connected
socket whose peer matches its source before the unconnected one, so every agent that has
authenticated gets a queue of its own, and everything else (a storm, forged or not, from one
source or many, and new agents' first frames) lands in the main socket's queue.

The receive thread reads every agent socket that is ready first, then at most `MAIN_BATCH`
datagrams of the main socket, and from the main socket only ``unknown_rate`` datagrams per
second in all (a token bucket): beyond it the main socket is not read at all and the kernel
drops the excess when its small buffer is full. A storm then costs the agents neither a queue
position nor, beyond that budget, any of the proxy's CPU. A storm that spoofs an agent's own
address reaches that agent's socket (the per-source limit of the core then applies, and only
that agent suffers).

Addresses are learned only from authenticated frames (the proxy calls `learn`) and forgotten
when no agent uses them (`forget`), so the sockets are bounded by the agents. Sharded workers
(``--workers``) keep their steered sockets without isolation (``isolate=False``).
"""

from __future__ import annotations

import logging
import selectors
import socket
import struct
import sys
import time

from udp_proxy.core import TokenBucket
from udp_proxy.link_state import Address

LOG = logging.getLogger(__name__)
MAX_DATAGRAM = 2048
MAIN_BATCH = 16
"""Datagrams read from the main socket per round, at most."""
AGENT_BATCH = 64
"""Datagrams read from one agent's socket per round, at most."""
UNKNOWN_RATE = 2000.0
"""Datagrams per second read from the main socket (addresses not yet authenticated), all
sources together: a whole fleet (re)joins at once on it (each agent moves to its own socket
after its first valid frame), and it is the most a storm makes the proxy read and verify."""
UNKNOWN_BURST = 400.0
MAIN_BUFFER = 1 << 18
"""Receive buffer of the main socket with isolation: small, so a storm's backlog in it is
short and a joining agent's frame is not read seconds late."""

SO_TIMESTAMPNS = 35
"""Linux's socket option for nanosecond arrival stamps (asm-generic/socket.h); Python's
socket module does not export it."""
_TIMESPEC = struct.Struct("@ll")
_ANCILLARY_SPACE = socket.CMSG_SPACE(_TIMESPEC.size)

Received = tuple[bytes, Address, int]
"""datagram, sender, arrival [ns, Unix epoch]"""


class Intake:
    """The main socket and the agents' connected sockets, read in priority order."""

    def __init__(
        self,
        main: socket.socket,
        isolate: bool,
        unknown_rate: float = UNKNOWN_RATE,
        unknown_burst: float = UNKNOWN_BURST,
    ) -> None:
        self.main = main
        self.isolate = isolate
        self.kernel_stamps = enable_kernel_stamps(main)
        self.main.setblocking(False)
        if isolate:
            main.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, MAIN_BUFFER)
            # lets the agents' connected sockets share the port; set after the bind, so a
            # second proxy (a standby's probe) still cannot bind it
            main.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._budget = TokenBucket(unknown_rate, unknown_burst) if isolate else None
        self._rate = unknown_rate
        self._selector = selectors.DefaultSelector()
        self._selector.register(main, selectors.EVENT_READ)
        self._main_registered = True
        self.agents: dict[Address, socket.socket] = {}
        self.unknown_unread = 0
        """times the main socket was left unread because its budget was spent"""
        self.refused = 0
        """ICMP port-unreachable errors reported on the agents' sockets"""

    def learn(self, address: Address) -> None:
        """Give ``address`` (an agent's, authenticated) a connected socket of its own."""
        if not self.isolate or address in self.agents:
            return
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            sock.bind(self.main.getsockname()[:2])
            sock.connect(address)
        except OSError as error:
            sock.close()
            LOG.warning("no socket of its own for %s: %s", address, error)
            return
        enable_kernel_stamps(sock)
        sock.setblocking(False)
        self.agents[address] = sock
        self._selector.register(sock, selectors.EVENT_READ)

    def forget(self, address: Address) -> None:
        """Close the socket of an address no agent uses any more."""
        sock = self.agents.pop(address, None)
        if sock is not None:
            self._selector.unregister(sock)
            sock.close()

    def read(self, timeout: float) -> list[Received]:
        """Wait up to ``timeout`` for datagrams; return the agents' first, then the main
        socket's (within its budget)."""
        wait = timeout
        if self._budget is not None:
            allowed = self._budget.available(time.time_ns())
            if allowed and not self._main_registered:
                self._selector.register(self.main, selectors.EVENT_READ)
                self._main_registered = True
            elif not allowed:
                if self._main_registered:
                    self._selector.unregister(self.main)
                    self._main_registered = False
                    self.unknown_unread += 1
                wait = min(timeout, 1.0 / self._rate)
        ready = [key.fileobj for key, _ in self._selector.select(wait)]
        received: list[Received] = []
        main_ready = False
        for sock in ready:
            if sock is self.main:
                main_ready = True
            else:
                assert isinstance(sock, socket.socket)
                received.extend(self._drain(sock, AGENT_BATCH, None))
        if main_ready:
            received.extend(self._drain(self.main, MAIN_BATCH, self._budget))
        return received

    def _drain(self, sock: socket.socket, limit: int, budget: TokenBucket | None) -> list[Received]:
        out: list[Received] = []
        while len(out) < limit:
            if budget is not None and not budget.take(time.time_ns()):
                break
            try:
                out.append(self._receive(sock))
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionRefusedError:
                # an ICMP "port unreachable" for a command the agent's closed port refused:
                # reported on its connected socket, and consumed by this read
                self.refused += 1
        return out

    def _receive(self, sock: socket.socket) -> Received:
        """One datagram, its sender and its arrival: the kernel's stamp where available, so
        the time it waited in a queue is the cloud's, not the uplink's."""
        if not self.kernel_stamps:
            data, sender = sock.recvfrom(MAX_DATAGRAM)
            return data, (str(sender[0]), int(sender[1])), time.time_ns()
        data, ancillary, _flags, sender = sock.recvmsg(MAX_DATAGRAM, _ANCILLARY_SPACE)
        address = (str(sender[0]), int(sender[1]))
        for level, kind, payload in ancillary:
            if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS and len(payload) >= 16:
                seconds, nanoseconds = _TIMESPEC.unpack_from(payload)
                return data, address, seconds * 1_000_000_000 + nanoseconds
        return data, address, time.time_ns()

    def close(self) -> None:
        """Close the agents' sockets (the main socket stays its owner's)."""
        for address in list(self.agents):
            self.forget(address)
        self._selector.close()


def enable_kernel_stamps(sock: socket.socket) -> bool:
    """Ask Linux to stamp each datagram on arrival (CLOCK_REALTIME); return whether it will."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
    except OSError:
        return False
    return True

"""The synthetic agent side of `fleet bench proxy`, run as a child process.

N UDP sockets on 127.0.0.1, one per agent as real vehicles have, send authenticated
odometry round robin, one frame every 1/(N x rate) s, and read the answers. Arrivals are
the kernel's receive stamps (SO_TIMESTAMPNS), so the time this Python loop takes to read an
answer is not counted against the server.
"""

from __future__ import annotations

import contextlib
import multiprocessing.connection
import multiprocessing.synchronize
import random
import selectors
import socket
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass

from cnmpc_fleet.bench.report import summary
from udp_proxy.intake import SO_TIMESTAMPNS
from udp_proxy.link_state import Address
from udp_proxy.wire import (
    CommandFrame,
    FrameType,
    HelloFrame,
    HelloState,
    OdometryFrame,
    Receiver,
    SequenceCounter,
    encode,
    initial_sequence,
)

BENCH_KEY = bytes(range(32))
WARMUP_LIMIT_S = 120.0
"""How long every agent may take to get its first answer (DDS discovery, on a busy host)."""
_TIMESPEC = struct.Struct("@ll")
_HEADER = struct.Struct("<QQ")  # sequence, sent_ns at offset 8


@dataclass(frozen=True)
class Load:
    """The synthetic agents' traffic."""

    agents: int = 100
    rate: float = 50.0
    """odometry frames per agent per second"""
    seconds: float = 10.0
    """measured window"""
    warmup: float = 1.0
    """after every agent got its first answer"""


class _Agents:
    """N agent sockets, their sequence counters and what came back."""

    def __init__(self, server: Address, count: int, mode: str) -> None:
        self.server = server
        self.mode = mode
        self.selector = selectors.DefaultSelector()
        self.sockets = [_agent_socket(self.selector, agent) for agent in range(1, count + 1)]
        self.sequences = [SequenceCounter(initial_sequence(time.time_ns())) for _ in self.sockets]
        self.receiver = Receiver(BENCH_KEY, expect=frozenset({FrameType.COMMAND}))
        self.measuring = False
        self.sent: set[tuple[int, int]] = set()
        self.answered: set[tuple[int, int]] = set()
        self.heard: set[int] = set()
        self.round_trips: list[float] = []
        self.proxy_times: list[float] = []

    def hello(self) -> None:
        """Announce every agent (the proxy opens its ROS endpoints on the first frame)."""
        for agent, sock in enumerate(self.sockets, start=1):
            frame = HelloFrame(
                agent, self.sequences[agent - 1].take(), time.time_ns(), HelloState.JOIN
            )
            sock.sendto(encode(frame, BENCH_KEY), self.server)

    def send(self, agent: int) -> None:
        """Send one odometry frame from ``agent``, stamped now."""
        sequence = self.sequences[agent - 1].take()
        frame = OdometryFrame(
            agent,
            sequence,
            time.time_ns(),
            (0.0, 0.0, 1.0),
            (0.0,) * 3,
            (1.0, 0.0, 0.0, 0.0),
            (0.0,) * 3,
        )
        self.sockets[agent - 1].sendto(encode(frame, BENCH_KEY), self.server)
        if self.measuring:
            self.sent.add((agent, sequence))

    def receive(self, timeout: float) -> None:
        """Read every waiting answer, waiting up to ``timeout`` s for the first."""
        for key, _ in self.selector.select(timeout):
            sock: socket.socket = key.fileobj  # type: ignore[assignment]
            while True:
                try:
                    data, ancillary, _, _ = sock.recvmsg(2048, socket.CMSG_SPACE(_TIMESPEC.size))
                except BlockingIOError:
                    break
                self._answer(key.data, data, _arrival(ancillary))

    def _answer(self, agent: int, data: bytes, arrival_ns: int) -> None:
        """Record the first answer to each odometry frame sent in the measured window."""
        if self.mode == "echo":
            if data[3] != FrameType.ODOMETRY:
                return
            sequence, sent_ns = _HEADER.unpack_from(data, 8)
            proxy_ns = None
        else:
            frame = self.receiver.accept(data)
            if not isinstance(frame, CommandFrame):
                return
            sequence, sent_ns = frame.odom_sequence, frame.odom_sent_ns
            proxy_ns = frame.sent_ns - frame.odom_received_ns
        self.heard.add(agent)
        key = (agent, sequence)
        if key not in self.sent or key in self.answered:
            return
        self.answered.add(key)
        self.round_trips.append((arrival_ns - sent_ns) / 1e3)
        if proxy_ns is not None:
            self.proxy_times.append(proxy_ns / 1e3)


def _agent_socket(selector: selectors.BaseSelector, agent: int) -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 18)
    sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
    sock.bind(("127.0.0.1", 0))
    sock.setblocking(False)
    selector.register(sock, selectors.EVENT_READ, agent)
    return sock


def _arrival(ancillary: list[tuple[int, int, bytes]]) -> int:
    for level, kind, payload in ancillary:
        if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS:
            seconds, nanoseconds = _TIMESPEC.unpack_from(payload)
            return int(seconds * 1_000_000_000 + nanoseconds)
    return time.time_ns()


def agent_side(
    connection: multiprocessing.connection.Connection, server: Address, load: Load, mode: str
) -> None:
    """Child process: warm up until every agent is answered, measure, report."""
    agents = _Agents(server, load.agents, mode)
    agents.hello()
    _paced(agents, load, WARMUP_LIMIT_S, until=lambda: len(agents.heard) == load.agents)
    _paced(agents, load, load.warmup)
    agents.measuring = True
    connection.send("measuring")
    start = time.perf_counter()
    _paced(agents, load, load.seconds)
    achieved = time.perf_counter() - start
    agents.measuring = False
    drain_until = time.monotonic() + 0.5
    while time.monotonic() < drain_until:
        agents.receive(0.05)
    connection.send("done")
    connection.send(
        {
            "frames": len(agents.sent),
            "lost": len(agents.sent) - len(agents.answered),
            "achieved_rate_hz": round(len(agents.sent) / achieved / load.agents, 2),
            "round_trip_us": rounded_summary(summary(agents.round_trips)),
            "proxy_us": rounded_summary(summary(agents.proxy_times)),
        }
    )


def _paced(
    agents: _Agents, load: Load, seconds: float, until: Callable[[], bool] | None = None
) -> None:
    """Send one odometry frame every 1/(agents x rate) s, round robin, reading in between,
    for ``seconds`` or until ``until()`` holds (then failing if it never does)."""
    interval = 1.0 / (load.agents * load.rate)
    start = time.monotonic()
    due, turn = start, 0
    while not (until is not None and until()):
        now = time.monotonic()
        if now >= start + seconds:
            if until is not None:
                raise RuntimeError(f"{len(agents.heard)} agents answered in {seconds:.0f} s")
            return
        while due <= now:
            agents.send(turn % load.agents + 1)
            turn += 1
            due = start + turn * interval
        agents.receive(0.0)
        # epoll waits in whole milliseconds, which would send in bursts of five; a sleep
        # (hrtimer) keeps the 200 us spacing. Arrivals carry kernel stamps, so answers
        # read a little later are measured all the same.
        time.sleep(max(0.0, due - time.monotonic()))


def rounded_summary(values: dict[str, float]) -> dict[str, float]:
    """Round a `summary` to 0.1 us, as every mode of the bench reports it."""
    return {key: round(value, 1) for key, value in values.items()}


def storm_side(server: Address, rate: float, stop: multiprocessing.synchronize.Event) -> None:
    """Child process: hostile datagrams at ``rate`` per second until ``stop``.

    A third of each kind: frames with a valid header for a real agent id and a forged tag
    (the expensive case: each costs the proxy an HMAC), valid frames signed with another key
    for random agent ids, and garbage of random lengths. None can be accepted; all are
    counted by the proxy under a drop reason.
    """
    rng = random.Random(13)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setblocking(False)
    other_key = bytes(range(100, 132))
    start = time.monotonic()
    sent = 0
    while not stop.is_set():
        due = int((time.monotonic() - start) * rate)
        while sent < due:
            kind = sent % 3
            agent = rng.randint(1, 100)
            frame = OdometryFrame(
                agent, rng.getrandbits(62), time.time_ns(), (0.0, 0.0, 1.0), (0.0,) * 3,
                (1.0, 0.0, 0.0, 0.0), (0.0,) * 3,
            )  # fmt: skip
            if kind == 0:
                data = encode(frame, BENCH_KEY)[:-16] + rng.randbytes(16)
            elif kind == 1:
                data = encode(frame, other_key)
            else:
                data = rng.randbytes(rng.randint(1, 200))
            with contextlib.suppress(BlockingIOError):
                sock.sendto(data, server)
            sent += 1
        time.sleep(0.001)
    sock.close()

"""A stand-in for the proxy and its CNMPCs on 127.0.0.1, for the simulator's tests.

It decodes odometry frames with the real codec, answers each with a command frame from a PD
position loop (sim.standin.pd_answer) toward a per-agent target, and keeps what it sent so a
test can replay it. Stepped by the test (`serve`) or in a background thread (`start`).
"""

from __future__ import annotations

import selectors
import socket
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

from sim.standin import pd_answer
from udp_proxy.wire import (
    FrameType,
    HelloFrame,
    OdometryFrame,
    Receiver,
    SequenceCounter,
    encode,
)

Vector3 = tuple[float, float, float]

FlyFunction = Callable[..., None]
"""The type of the `fly` fixture: fly(runner, controller, seconds, each_step=None)."""


@dataclass
class LoopbackController:
    """PD hover/setpoint controller speaking the wire format over a loopback UDP socket."""

    key: bytes
    targets: dict[int, Vector3] = field(default_factory=dict)
    """Where each agent should go; unlisted agents hover 1 m above their first report."""
    paused: bool = False
    """While True, odometry is read but no command is sent (a cut downlink)."""
    generation: int = 1
    sent: list[bytes] = field(default_factory=list)
    odometry: Counter[int] = field(default_factory=Counter)
    hellos: list[HelloFrame] = field(default_factory=list)
    addresses: dict[int, tuple[str, int]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self._socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._socket.bind(("127.0.0.1", 0))
        self._socket.setblocking(False)
        self._receiver = Receiver(self.key, expect=frozenset({FrameType.ODOMETRY, FrameType.HELLO}))
        self._sequence = SequenceCounter(1)
        self._thread: threading.Thread | None = None
        self._running = threading.Event()

    @property
    def address(self) -> tuple[str, int]:
        """Return the address agents send their frames to."""
        host, port = self._socket.getsockname()[:2]
        return str(host), int(port)

    def serve(self) -> int:
        """Answer every waiting frame; return how many odometry frames were read."""
        count = 0
        while True:
            try:
                data, sender = self._socket.recvfrom(2048)
            except OSError:
                return count
            frame = self._receiver.accept(data)
            if isinstance(frame, HelloFrame):
                self.hellos.append(frame)
            elif isinstance(frame, OdometryFrame):
                count += 1
                self._answer(frame, sender)

    def _answer(self, frame: OdometryFrame, sender: tuple[str, int]) -> None:
        self.odometry[frame.agent_id] += 1
        self.addresses[frame.agent_id] = sender
        x, y, _ = frame.position
        target = self.targets.setdefault(frame.agent_id, (x, y, 1.0))
        if self.paused:
            return
        answer = pd_answer(
            frame, target, self._sequence.take(), time.time_ns(), self.generation, "loopback-pd"
        )
        datagram = encode(answer, self.key)
        self.sent.append(datagram)
        self._socket.sendto(datagram, sender)

    def start(self) -> None:
        """Serve from a background thread until `stop`."""
        self._running.set()
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        with selectors.DefaultSelector() as selector:
            selector.register(self._socket, selectors.EVENT_READ)
            while self._running.is_set():
                if selector.select(timeout=0.01):
                    self.serve()

    def stop(self) -> None:
        """Stop the thread (if any) and close the socket."""
        self._running.clear()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self._socket.close()

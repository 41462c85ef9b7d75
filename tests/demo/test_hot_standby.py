"""Hot-standby controllers (issue 13, item 8): ``spec.replicas: 2`` on real processes.

Two real `fleet cnmpc` instances of cnmpc-1 (CasADi solves, rclpy on DDS) get the same
odometry and keep warm plans; the real proxy (real UDP, command key) forwards one instance
per agent. Two agents hover, sending authenticated odometry at 50 Hz over UDP. SIGKILL of the
driving instance: the other one's commands reach both agents before they would hold.
"""

from __future__ import annotations

import dataclasses
import secrets
import signal
import socket
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from cnmpc_fleet.ros.transport import Transport, open_transport
from cnmpc_fleet.spec.model import FailsafeSpec, FleetSpec
from fleet_app.demo.scheduler import LocalScheduler
from udp_proxy.proxy import Proxy
from udp_proxy.settings import ProxySettings
from udp_proxy.wire import (
    CommandFrame,
    FrameType,
    HelloFrame,
    HelloState,
    OdometryFrame,
    Receiver,
    encode,
    initial_sequence,
)

pytestmark = [pytest.mark.slow, pytest.mark.dds]
READY_TIMEOUT = 600.0
"""Wall seconds a controller process may take to start (imports, solver build, warm-up,
first solve): behaviour, not speed, so generous enough for a machine as loaded as it gets."""
FLEET = "standby"


class HoveringAgent:
    """One agent at 1 m: odometry at 50 Hz to the proxy, command arrival times noted."""

    def __init__(self, agent_id: int, key: bytes, proxy: tuple[str, int]) -> None:
        self.agent_id, self.key, self.proxy = agent_id, key, proxy
        self.socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.socket.bind(("127.0.0.1", 0))
        self.socket.settimeout(0.02)
        self.sequence = initial_sequence(time.time_ns())
        self.arrivals: list[float] = []
        self._receiver = Receiver(key, expect=frozenset({FrameType.COMMAND}), agent_id=agent_id)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> HoveringAgent:
        self.sequence += 1
        hello = HelloFrame(self.agent_id, self.sequence, time.time_ns(), HelloState.JOIN)
        self.socket.sendto(encode(hello, self.key), self.proxy)
        self._thread.start()
        return self

    def _run(self) -> None:
        x = 1.5 * (self.agent_id - 1)
        while not self._stop.is_set():
            self.sequence += 1
            still = (0.0, 0.0, 0.0)
            frame = OdometryFrame(
                self.agent_id, self.sequence, time.time_ns(), (x, 0.0, 1.0), still,
                (1.0, 0.0, 0.0, 0.0), still,
            )  # fmt: skip
            self.socket.sendto(encode(frame, self.key), self.proxy)
            try:
                while True:
                    data, _ = self.socket.recvfrom(2048)
                    if isinstance(self._receiver.accept(data), CommandFrame):
                        self.arrivals.append(time.monotonic())
            except TimeoutError:
                continue

    def gap_around(self, moment: float) -> float:
        """Seconds between the last command before ``moment`` and the first after it."""
        before = max(t for t in self.arrivals if t <= moment)
        return min(t for t in self.arrivals if t > moment) - before

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=10)
        self.socket.close()


@pytest.fixture
def transports() -> Iterator[tuple[Transport, Transport]]:
    with open_transport("test_standby_proxy") as proxy, open_transport("test_standby") as cloud:
        yield proxy, cloud


def wait_for(predicate: object, what: str, timeout: float = 90.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if callable(predicate) and predicate():
            return
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def test_killing_the_driving_instance_hands_every_agent_to_the_warm_one(
    transports: tuple[Transport, Transport], tmp_path: Path
) -> None:
    proxy_node, cloud = transports
    link_key, command_key = secrets.token_bytes(32), secrets.token_bytes(32)
    settings = ProxySettings(("127.0.0.1", 0), None, None, FLEET, command_key=command_key)
    spec = dataclasses.replace(FleetSpec(agents=2), agent_max=2, replicas=2)
    scheduler = LocalScheduler(
        spec, cloud, FLEET, tmp_path, ready_timeout=READY_TIMEOUT, command_key=command_key
    )
    agents: list[HoveringAgent] = []
    with Proxy(settings, link_key, proxy_node) as proxy:
        try:
            agents = [HoveringAgent(i, link_key, proxy.address).start() for i in (1, 2)]
            handover = scheduler.apply(2)
            assert handover.controllers == {"cnmpc-1": ((1, 2), 1)}
            (controller,) = scheduler.running.values()
            assert [c.instance for c in controller.instances()] == ["a", "b"]

            def both_instances_answer() -> bool:
                dropped = proxy.snapshot().stats.dropped
                return dropped["standby_instance"] >= 20 and len(proxy.snapshot().drivers) == 2

            wait_for(both_instances_answer, "both instances to command (one kept as standby)")
            drivers = proxy.snapshot().drivers
            assert set(drivers.values()) <= {"a", "b"}, drivers
            driving = drivers[1]  # agent 2 may be driven by either (whichever answered first)
            handed = sum(instance == driving for instance in drivers.values())
            (victim,) = [c for c in controller.instances() if c.instance == driving]
            survivor = "b" if driving == "a" else "a"
            time.sleep(1.0)

            victim.process.send_signal(signal.SIGKILL)
            killed = time.monotonic()
            victim.process.wait(timeout=30)
            wait_for(
                lambda: all(a.arrivals and a.arrivals[-1] > killed + 1.0 for a in agents),
                "commands a second after the kill",
            )
            snapshot = proxy.snapshot()
            assert snapshot.drivers == {1: survivor, 2: survivor}
            assert snapshot.stats.instance_failovers >= handed, "each of its agents handed over"
            gaps = [a.gap_around(killed) for a in agents]
            print(f"command gaps at the SIGKILL: {[round(g, 3) for g in gaps]} s")
            hold_after = FailsafeSpec().hold_after
            assert max(gaps) < hold_after, f"an agent held: gaps {gaps} s"
            scheduler.check_alive()  # one instance left: the controller still runs
        finally:
            for agent in agents:
                agent.stop()
            scheduler.close()

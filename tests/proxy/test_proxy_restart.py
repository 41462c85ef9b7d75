"""A proxy killed mid-migration restarts from its state file: same controller, no replays.

Real process (`python -m udp_proxy.cli --state FILE`), SIGKILL (no final save), real UDP on
127.0.0.1, real DDS on loopback for the assignment and two controllers.
"""

from __future__ import annotations

import json
import socket
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from proxy_helpers import TIMEOUT_S, scrape, wait_until
from proxy_process import ProxyProcess

from cnmpc_fleet.ros.fleet_msgs import Assignment, AttitudeThrustCommand, ControllerAssignment
from cnmpc_fleet.ros.msgs import Odometry
from cnmpc_fleet.ros.transport import LATCHED, Transport, open_transport
from udp_proxy.link_state import Address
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

pytestmark = [pytest.mark.dds, pytest.mark.slow]

AGENT = 5
FLEET = "restart"


class Agent:
    """Agent 5's end of the tunnel: odometry at 50 Hz to wherever the proxy is now."""

    def __init__(self, key: bytes, proxy: Address) -> None:
        self.key = key
        self.proxy = proxy
        self.socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.socket.bind(("127.0.0.1", 0))
        self.socket.settimeout(0.02)
        self.sequence = initial_sequence(time.time_ns())
        self.sent: list[tuple[int, bytes]] = []
        """(sequence, datagram) of every odometry frame sent"""
        self.controllers: list[str] = []
        self._receiver = Receiver(key, expect=frozenset({FrameType.COMMAND}), agent_id=AGENT)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> Agent:
        self._send(HelloFrame(AGENT, self._next(), time.time_ns(), HelloState.JOIN))
        self._thread.start()
        return self

    def _next(self) -> int:
        self.sequence += 1
        return self.sequence

    def _send(self, frame: HelloFrame | OdometryFrame) -> None:
        datagram = encode(frame, self.key)
        if isinstance(frame, OdometryFrame):
            self.sent.append((frame.sequence, datagram))
        self.socket.sendto(datagram, self.proxy)

    def _run(self) -> None:
        while not self._stop.is_set():
            level = (1.0, 0.0, 0.0, 0.0)
            still = (0.0, 0.0, 0.0)
            frame = OdometryFrame(
                AGENT, self._next(), time.time_ns(), (0.0, 0.0, 1.0), still, level, still
            )
            self._send(frame)
            try:
                while True:
                    data, _ = self.socket.recvfrom(2048)
                    command = self._receiver.accept(data)
                    if isinstance(command, CommandFrame):
                        self.controllers.append(command.controller_id)
            except TimeoutError:
                continue

    def commanded_by(self, controller: str) -> bool:
        """Whether the newest command received came from ``controller``."""
        return bool(self.controllers) and self.controllers[-1] == controller

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=TIMEOUT_S)
        self.socket.close()


class Controllers:
    """Two controllers answering agent 5's odometry; each can be switched on and off."""

    def __init__(self, transport: Transport) -> None:
        self.on = {"ctl-a": True, "ctl-b": False}
        self._generation = {"ctl-a": 1, "ctl-b": 2}
        self._commands = transport.publisher(f"/uav{AGENT}/command", AttitudeThrustCommand)
        self._odometry = transport.subscribe(f"/uav{AGENT}/odometry", Odometry, self._answer)

    def _answer(self, odometry: Odometry) -> None:
        for name, on in list(self.on.items()):
            if on:
                self._commands.publish(
                    AttitudeThrustCommand(
                        agent_id=AGENT,
                        controller_id=name,
                        generation=self._generation[name],
                        odometry_stamp=odometry.header.stamp,
                        thrust=9.81,
                    )
                )


@pytest.fixture
def cloud() -> Iterator[tuple[Transport, Controllers]]:
    with open_transport("test_restart_cloud") as transport:
        yield transport, Controllers(transport)


def replays_refused(proxy: ProxyProcess) -> float:
    """Uplink frames the proxy refused as replayed or too old."""
    metrics = scrape(proxy.http)
    return sum(
        metrics.get(f'fleet_proxy_frames_dropped_total{{reason="{reason}"}}', 0.0)
        for reason in ("replayed", "too_old")
    )


def saved_generation(state: Path) -> int | None:
    """The assignment generation in the state file (None until one is written)."""
    if not state.exists():
        return None
    generation: int | None = json.loads(state.read_text())["generation"]
    return generation


def assignment(generation: int, owner: str, owner_generation: int) -> Assignment:
    return Assignment(
        generation=generation,
        fleet=FLEET,
        controllers=[ControllerAssignment(owner, [AGENT], owner_generation)],
    )


def test_a_killed_proxy_restarts_mid_migration_with_the_same_controller_and_no_replays(
    tmp_path: Path, key: bytes, cloud: tuple[Transport, Controllers]
) -> None:
    transport, controllers = cloud
    key_file = tmp_path / "link.key"
    key_file.write_text(key.hex() + "\n")
    key_file.chmod(0o600)
    state = tmp_path / "proxy-state.json"
    flags = ("--state", str(state), "--state-interval", "0.1")
    planner = transport.publisher("/fleet/assignment", Assignment, LATCHED)
    planner.publish(assignment(1, "ctl-a", 1))

    first = ProxyProcess(key_file, *flags, fleet=FLEET)
    agent = Agent(key, first.udp).start()
    try:
        wait_until(lambda: agent.commanded_by("ctl-a"), "ctl-a commands agent 5")
        planner.publish(assignment(2, "ctl-b", 2))  # ctl-b owns it, but has not spoken yet
        wait_until(lambda: saved_generation(state) == 2, "generation 2 saved")
        wait_until(lambda: len(agent.sent) >= 30, "30 odometry frames sent")
        before_crash = agent.sent[-20:]
        first.kill()
        (floor,) = [
            sequence
            for agent_id, kind, sequence in json.loads(state.read_text())["replayFloors"]
            if (agent_id, kind) == (AGENT, "odometry")
        ]
        refusable = sum(sequence <= floor for sequence, _ in before_crash)
        assert refusable >= 10, f"the last save is at most 0.1 s old: {refusable} of 20 refusable"

        second = ProxyProcess(key_file, *flags, fleet=FLEET)
        agent.proxy = second.udp
        heard = len(agent.controllers)
        wait_until(lambda: len(agent.controllers) > heard + 5, "commands after the restart")
        assert set(agent.controllers[heard:]) == {"ctl-a"}, "the agent stays with ctl-a"
        assert any("restored from" in line for line in second.log)

        intruder = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for _, datagram in before_crash:
            intruder.sendto(datagram, second.udp)
        intruder.close()
        wait_until(lambda: replays_refused(second) == refusable, "the replays counted")
        time.sleep(0.5)
        assert replays_refused(second) == refusable, "frames after the last save pass once"
        heard = len(agent.controllers)
        wait_until(lambda: len(agent.controllers) > heard + 5, "commands still reach the agent")

        controllers.on["ctl-b"] = True
        wait_until(lambda: agent.commanded_by("ctl-b"), "ctl-b takes over")
        heard = len(agent.controllers)
        wait_until(lambda: len(agent.controllers) > heard + 10, "more commands")
        assert set(agent.controllers[heard:]) == {"ctl-b"}, "ctl-a never again"
        assert second.stop() == 0
        saved = json.loads(state.read_text())
        assert saved["active"] == {str(AGENT): ["ctl-b", 2]}, "saved on a clean stop"
    finally:
        agent.stop()
        for child in (first, locals().get("second")):
            if child is not None and child.process.poll() is None:
                child.kill()


def test_a_corrupt_state_file_is_set_aside_and_the_proxy_starts_fresh(
    tmp_path: Path, key: bytes
) -> None:
    key_file = tmp_path / "link.key"
    key_file.write_text(key.hex() + "\n")
    key_file.chmod(0o600)
    state = tmp_path / "proxy-state.json"
    state.write_text('{"version": 1, "fleet": "restart", "savedNs": "soon"')
    child = ProxyProcess(key_file, "--state", str(state), fleet=FLEET)
    try:
        assert (tmp_path / "proxy-state.json.bad").exists(), "kept for a post-mortem"
        assert scrape(child.http)["fleet_proxy_state_errors_total"] == 1
        wait_until(state.exists, "a fresh state file written")
        assert json.loads(state.read_text())["generation"] is None
        assert child.stop() == 0
    finally:
        if child.process.poll() is None:
            child.kill()

"""`fleet proxy --workers N`: one port, N processes, each agent always steered to the same one."""

from __future__ import annotations

import dataclasses
import os
import re
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from proxy_helpers import TIMEOUT_S, healthz, scrape, wait_until

from cnmpc_fleet.ros.fleet_msgs import Assignment, AttitudeThrustCommand, ControllerAssignment
from cnmpc_fleet.ros.msgs import Odometry
from cnmpc_fleet.ros.transport import LATCHED, open_transport
from udp_proxy.link_state import Address
from udp_proxy.settings import ProxySettings
from udp_proxy.shards import bind_shards, shard_of, steering_program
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
from udp_proxy.workers import worker_settings


def test_the_kernel_steers_each_agent_to_the_socket_shard_of_names() -> None:
    sockets = bind_shards(("127.0.0.1", 0), 3, 1 << 20)
    port = sockets[0].getsockname()[1]
    try:
        assert {s.getsockname()[1] for s in sockets} == {port}
        for sock in sockets:
            sock.settimeout(2.0)
        agent_ids = [1, 2, 3, 4, 5, 6, 7, 255, 256, 257, 1000, 70_000]
        for agent_id in agent_ids:
            sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sender.sendto(b"FLT\x01" + struct.pack("<I", agent_id) + bytes(40), ("127.0.0.1", port))
            sender.close()
        for index, sock in enumerate(sockets):
            expected = sorted(a for a in agent_ids if shard_of(a, 3) == index)
            got = sorted(struct.unpack_from("<I", sock.recv(64), 4)[0] for _ in expected)
            assert got == expected
    finally:
        for sock in sockets:
            sock.close()


def test_worker_counts_outside_the_range_are_refused() -> None:
    for workers in (0, 65):
        with pytest.raises(ValueError, match=r"workers must be 1\.\.64"):
            steering_program(workers)


def test_each_worker_gets_its_own_metrics_port_and_state_file() -> None:
    state = Path("/s/p.json")
    base = ProxySettings(("0.0.0.0", 9000), None, ("0.0.0.0", 9100), "f", state_file=state)
    second = worker_settings(base, 1)
    assert second.metrics == ("0.0.0.0", 9102) and second.state_file == Path("/s/p.json.1")
    assert worker_settings(base, 0).metrics == ("0.0.0.0", 9101), "9100 is the group's health"
    assert second.listen == base.listen
    assert worker_settings(dataclasses.replace(base, metrics=("h", 0)), 1).metrics == ("h", 0)


READY = re.compile(r"\[worker (\d+)\]: proxy on udp://[\d.]+:(\d+), metrics http://([\d.]+):(\d+)")
WORKER = re.compile(r"worker (\d+): pid (\d+)")
HEALTH = re.compile(r"workers' health on http://([\d.]+):(\d+)")


class Supervisor:
    """`python -m udp_proxy.cli --workers 2` and what it logged (read on a thread)."""

    def __init__(self, key_file: Path, state: Path) -> None:
        command = [sys.executable, "-m", "udp_proxy.cli", "--key", str(key_file), "--fleet", "s"]
        command += ["--listen", "127.0.0.1:0", "--metrics", "127.0.0.1:0", "--workers", "2"]
        command += ["--state", str(state), "--state-interval", "0.1"]
        self.process = subprocess.Popen(command, stderr=subprocess.PIPE, text=True)
        self.lines: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.process.stderr is not None
        for line in self.process.stderr:
            self.lines.append(line)

    def ready(self) -> list[tuple[int, int, Address]]:
        """(worker, udp port, metrics address) of every worker start logged, in log order."""
        found = [READY.search(line) for line in self.lines]
        return [(int(m[1]), int(m[2]), (m[3], int(m[4]))) for m in found if m]

    def metrics_of(self, worker: int) -> Address:
        """The metrics address worker ``worker`` logged last."""
        return [address for index, _, address in self.ready() if index == worker][-1]

    def health(self) -> Address | None:
        found = [HEALTH.search(line) for line in self.lines]
        return next(((m[1], int(m[2])) for m in found if m), None)

    def pids(self) -> dict[int, int]:
        found = [WORKER.search(line) for line in self.lines]
        return {int(m[1]): int(m[2]) for m in found if m}


@pytest.fixture
def supervisor(tmp_path: Path, key: bytes) -> Iterator[Supervisor]:
    key_file = tmp_path / "link.key"
    key_file.write_text(key.hex() + "\n")
    key_file.chmod(0o600)
    child = Supervisor(key_file, tmp_path / "state.json")
    yield child
    if child.process.poll() is None:
        child.process.kill()
        child.process.wait()


class Agents:
    """Agents 1..4, one socket each, odometry at 20 Hz; who got commands."""

    def __init__(self, key: bytes, port: int) -> None:
        self.key, self.port = key, port
        self.sockets = {a: socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for a in range(1, 5)}
        self.commanded: dict[int, int] = dict.fromkeys(self.sockets, 0)
        self.sequence = initial_sequence(time.time_ns())
        self.stop = threading.Event()
        for agent, sock in self.sockets.items():
            sock.bind(("127.0.0.1", 0))
            sock.setblocking(False)
            self._send(agent, HelloFrame(agent, self._next(), time.time_ns(), HelloState.JOIN))
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _next(self) -> int:
        self.sequence += 1
        return self.sequence

    def _send(self, agent: int, frame: HelloFrame | OdometryFrame) -> None:
        self.sockets[agent].sendto(encode(frame, self.key), ("127.0.0.1", self.port))

    def _run(self) -> None:
        receivers = {
            a: Receiver(self.key, expect=frozenset({FrameType.COMMAND}), agent_id=a)
            for a in self.sockets
        }
        still = (0.0, 0.0, 0.0)
        while not self.stop.wait(0.05):
            for agent, sock in self.sockets.items():
                frame = OdometryFrame(
                    agent, self._next(), time.time_ns(), (1.5 * agent, 0, 1), still,
                    (1.0, 0, 0, 0), still,
                )  # fmt: skip
                self._send(agent, frame)
                while True:
                    try:
                        data = sock.recv(2048)
                    except BlockingIOError:
                        break
                    if isinstance(receivers[agent].accept(data), CommandFrame):
                        self.commanded[agent] += 1

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=TIMEOUT_S)
        for sock in self.sockets.values():
            sock.close()


def test_two_workers_share_the_port_split_the_agents_and_a_killed_one_comes_back(
    supervisor: Supervisor, key: bytes
) -> None:
    wait_until(lambda: len(supervisor.ready()) == 2, "both workers ready")
    group = supervisor.health()
    assert group is not None
    wait_until(lambda: healthz(group) == 200, "the group healthy")
    ports = {port for _, port, _ in supervisor.ready()}
    assert len(ports) == 1, "one UDP port for every agent"
    (port,) = ports
    with open_transport("test_shards_controller") as node:
        node.publisher("/fleet/assignment", Assignment, LATCHED).publish(
            Assignment(1, "s", [ControllerAssignment("c", [1, 2, 3, 4], 1)])
        )
        keep = []
        for agent in range(1, 5):
            commands = node.publisher(f"/uav{agent}/command", AttitudeThrustCommand)

            def answer(msg: Odometry, agent: int = agent, commands: object = commands) -> None:
                commands.publish(  # type: ignore[attr-defined]
                    AttitudeThrustCommand(
                        agent_id=agent, controller_id="c", generation=1,
                        odometry_stamp=msg.header.stamp, thrust=9.81,
                    )
                )  # fmt: skip

            keep.append(node.subscribe(f"/uav{agent}/odometry", Odometry, answer))
        agents = Agents(key, port)
        try:
            wait_until(lambda: all(n > 5 for n in agents.commanded.values()), "all four flown")
            for index in (0, 1):
                page = scrape(supervisor.metrics_of(index))
                gauge = 'fleet_proxy_agent_reachable{{agent="{}"}}'
                reachable = {a for a in range(1, 5) if page.get(gauge.format(a))}
                assert reachable == {a for a in range(1, 5) if shard_of(a, 2) == index}

            victim = supervisor.pids()[1]
            os.kill(victim, signal.SIGKILL)
            wait_until(lambda: supervisor.pids()[1] != victim, "worker 1 restarted")
            wait_until(
                lambda: [w for w, _, _ in supervisor.ready()].count(1) == 2, "worker 1 ready again"
            )
            before = dict(agents.commanded)
            wait_until(
                lambda: all(agents.commanded[a] > before[a] + 5 for a in (1, 3)),
                "agents 1 and 3 commanded again by the restarted worker",
            )
            restarted = "worker 1 exited with code -9; restarting it"
            assert any(restarted in line for line in supervisor.lines)
            assert scrape(group)["fleet_proxy_worker_restarts_total"] == 1
            assert healthz(group) == 200
        finally:
            agents.close()
    supervisor.process.send_signal(signal.SIGTERM)
    assert supervisor.process.wait(timeout=TIMEOUT_S) == 0
    for pid in supervisor.pids().values():
        assert not Path(f"/proc/{pid}").exists() or "Z" in Path(f"/proc/{pid}/stat").read_text()

"""`fleet proxy` as its own process: it starts, serves /healthz and /metrics, bridges a frame
to ROS, and stops cleanly on SIGTERM."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from proxy_helpers import TIMEOUT_S, healthz, scrape, wait_until
from proxy_process import ProxyProcess

from cnmpc_fleet.ros.msgs import Odometry
from cnmpc_fleet.ros.transport import open_transport
from udp_proxy.wire import HelloFrame, HelloState, OdometryFrame, encode

pytestmark = [pytest.mark.dds, pytest.mark.slow]


@pytest.fixture
def proxy_process(tmp_path: Path, key: bytes) -> Iterator[ProxyProcess]:
    key_file = tmp_path / "link.key"
    key_file.write_text(key.hex() + "\n")
    key_file.chmod(0o600)
    child = ProxyProcess(key_file)
    yield child
    if child.process.poll() is None:
        child.process.kill()
        child.process.wait()


def test_the_proxy_process_bridges_a_frame_and_reports_itself(
    proxy_process: ProxyProcess, key: bytes
) -> None:
    assert any('"fleet": "t"' in line for line in proxy_process.log), "settings logged at start"
    assert healthz(proxy_process.http) == 200
    received: list[Odometry] = []
    with open_transport("test_cli_listener") as node:
        subscription = node.subscribe("/uav5/odometry", Odometry, received.append)
        agent = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        agent.bind(("127.0.0.1", 0))
        now = time.time_ns()
        agent.sendto(encode(HelloFrame(5, 1, now, HelloState.JOIN), key), proxy_process.udp)
        wait_until(lambda: subscription.publisher_count() > 0, "the proxy's /uav5/odometry")
        # The reader may see the writer before the writer sees the reader (DDS discovery is
        # not symmetric), and a volatile sample sent in between is lost: send until one lands.
        deadline = time.monotonic() + TIMEOUT_S
        sequence = 2
        while not received and time.monotonic() < deadline:
            frame = OdometryFrame(
                5,
                sequence,
                time.time_ns(),
                (1.0, 2.0, 3.0),
                (0.0,) * 3,
                (1.0, 0.0, 0.0, 0.0),
                (0.0,) * 3,
            )
            agent.sendto(encode(frame, key), proxy_process.udp)
            sequence += 1
            time.sleep(0.2)
        agent.close()
    assert received, "odometry on /uav5/odometry"
    assert received[0].pose.pose.position.z == 3.0
    assert received[0].child_frame_id == "uav5/base_link"
    metrics = scrape(proxy_process.http)
    assert metrics['fleet_proxy_frames_accepted_total{type="odometry"}'] >= 1
    assert metrics['fleet_proxy_agent_reachable{agent="5"}'] == 1
    assert proxy_process.stop() == 0
    assert any("stopped" in line for line in proxy_process.log)


def test_an_invalid_setting_exits_with_one_line_naming_it(tmp_path: Path) -> None:
    done = subprocess.run(
        [sys.executable, "-m", "udp_proxy.cli", "--listen", "127.0.0.1:99999"],
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
        env={**os.environ, "FLEET_LINK_KEY": "00" * 32},
    )
    assert done.returncode == 2
    assert done.stderr.strip().splitlines() == [
        "fleet proxy: error: --listen: must be HOST:PORT with port 0..65535, got '127.0.0.1:99999'"
    ]

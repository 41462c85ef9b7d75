"""`fleet discovery-server` (the wheels' Fast DDS discovery server, wrapped) serves two nodes.

The nodes run in a child process with `ROS_DISCOVERY_SERVER` pointing at the server and none
of the loopback defaults (as in a pod): they find each other through the server.
"""

from __future__ import annotations

import socket
import subprocess
import sys
from pathlib import Path

import pytest
from ros_helpers import TIMEOUT_S
from ros_netcheck import udp_sockets
from ros_peer import python_env

from cnmpc_fleet.ros.dds_env import USER_CHOICES
from cnmpc_fleet.ros.discovery_server import library_path, parse_listen, server_command

pytestmark = pytest.mark.dds

FLEET = Path(sys.executable).with_name("fleet")
CLIENTS = """
import sys, time
sys.path.insert(0, {here!r})
import ros_samples
from cnmpc_fleet.ros import msgs as m
from cnmpc_fleet.ros.transport import open_transport
from ros_helpers import Inbox, wait_until
with open_transport("talker") as a, open_transport("listener") as b:
    inbox = Inbox()
    b.subscribe("uav3/odometry", m.Odometry, inbox)
    publisher = a.publisher("uav3/odometry", m.Odometry)
    wait_until(lambda: publisher.subscription_count() >= 1, what="discovery via the server")
    sent = ros_samples.odometry(agent=3)
    publisher.publish(sent)
    assert inbox.wait_for() == sent
    print("ok", flush=True)
"""


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def test_two_nodes_meet_through_the_discovery_server() -> None:
    port = free_udp_port()
    server = subprocess.Popen(
        [str(FLEET), "discovery-server", "--listen", f"127.0.0.1:{port}"],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        env = python_env(**dict.fromkeys(USER_CHOICES))
        env["ROS_DISCOVERY_SERVER"] = f"127.0.0.1:{port}"
        here = str(Path(__file__).resolve().parent)
        done = subprocess.run(
            [sys.executable, "-c", CLIENTS.format(here=here)],
            env=env,
            capture_output=True,
            text=True,
            timeout=4 * TIMEOUT_S,
        )
        assert done.returncode == 0, done.stderr
        assert done.stdout.strip() == "ok"
        assert server.poll() is None, "the discovery server exited"
        # Its receive socket is on the port asked (bound to 0.0.0.0 whatever --listen says:
        # the address is the locator it announces; this test runs in a loopback-only namespace).
        assert port in {s.port for s in udp_sockets(server.pid)}
    finally:
        server.terminate()
        server.wait(timeout=TIMEOUT_S)


def test_the_wrapper_puts_the_wheels_libraries_on_the_path(tmp_path: Path) -> None:
    prefix = Path(sys.prefix)
    argv, env = server_command(prefix, "0.0.0.0", 11811, 0, {"LD_LIBRARY_PATH": "/mine"})
    binary = str(prefix / "bin" / "fast-discovery-server")
    assert argv == [binary, "-i", "0", "-l", "0.0.0.0", "-p", "11811"]
    parts = env["LD_LIBRARY_PATH"].split(":")
    assert parts[0] == str(prefix / "lib") and parts[-1] == "/mine"
    assert any(p.endswith("ros_fastrtps.libs") for p in parts)
    assert library_path(tmp_path, {}) == str(tmp_path / "lib")


@pytest.mark.parametrize("bad", ["11811", "host:", "h:0", "h:70000", ":1"])
def test_a_bad_listen_address_is_refused(bad: str) -> None:
    with pytest.raises(ValueError, match="HOST:PORT"):
        parse_listen(bad)

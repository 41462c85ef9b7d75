"""The robots' network for real: two fresh namespaces, a veth, the emulator, real UDP through it.

Both ends run in namespaces the test makes, so nothing touches the test's own namespace or
the host's. The numbers measured here are printed; the asserts are lower bounds (a delay can
only be added) and counts, which do not depend on how busy the machine is.
"""

from __future__ import annotations

import json
import os
import shutil
import statistics
import subprocess
import sys
import uuid
from collections.abc import Iterator

import pytest

from fleet_app.experiment.link import Direction, LinkProfile
from fleet_app.experiment.robotnet import (
    NETNS_DIR,
    RobotNetConfig,
    RobotNetwork,
    RobotNetworkError,
    in_netns,
)

pytestmark = [
    pytest.mark.netns,
    pytest.mark.skipif(
        os.geteuid() != 0
        or not all(shutil.which(t) for t in ("ip", "nsenter"))
        or not (shutil.which("iptables-legacy") or shutil.which("iptables")),
        reason="needs root, ip, nsenter and iptables",
    ),
]
PROBE = [sys.executable, "-m", "fleet_app.experiment.probe"]
PORT = "9999"


@pytest.fixture
def cluster_netns() -> Iterator[str]:
    name = f"t-clu-{uuid.uuid4().hex[:6]}"
    subprocess.run(["ip", "netns", "add", name], check=True)
    subprocess.run(in_netns(name, ["ip", "link", "set", "lo", "up"]), check=True)
    yield name
    subprocess.run(["ip", "netns", "del", name], check=False)


def _config(cluster: str, profile: LinkProfile) -> RobotNetConfig:
    return RobotNetConfig(
        name=f"t-rob-{uuid.uuid4().hex[:6]}", cluster_netns=cluster, profile=profile
    )


def _round_trips(net: RobotNetwork, count: int) -> list[float | None]:
    cluster = net.config.cluster_netns
    echo = subprocess.Popen(
        in_netns(cluster, [*PROBE, "echo", net.config.cluster_address, PORT]),
        stdout=subprocess.PIPE,
    )
    try:
        assert echo.stdout is not None and echo.stdout.readline().strip() == b"ready"
        ping = net.popen(
            [*PROBE, "ping", net.config.cluster_address, PORT, "--count", str(count)],
            stdout=subprocess.PIPE,
        )
        out, _ = ping.communicate(timeout=120)
        rtts: list[float | None] = json.loads(out)["rtt_ms"]
        return rtts
    finally:
        echo.terminate()
        echo.wait()


def test_udp_through_the_veth_is_delayed_both_ways_and_teardown_leaves_nothing(
    cluster_netns: str,
) -> None:
    profile = LinkProfile(Direction(15, 5), Direction(25, 5))
    net = RobotNetwork(_config(cluster_netns, profile))
    with net:
        rtts = [r for r in _round_trips(net, 200) if r is not None]
        assert len(rtts) == 200, "no loss configured, none expected"
        print(f"round trip [ms] min {min(rtts):.1f} median {statistics.median(rtts):.1f}")
        assert min(rtts) >= (15 - 5) + (25 - 5)
        assert statistics.median(rtts) >= 40 - 1
    assert net.link_stats["uplink"]["admitted"] >= 200
    assert net.link_stats["downlink"]["admitted"] >= 200
    assert net.leftovers() == []
    assert not (NETNS_DIR / net.config.name).exists()


def test_a_lossy_uplink_loses_datagrams_and_the_emulator_counts_them(cluster_netns: str) -> None:
    profile = LinkProfile(Direction(1, 0, loss=1.0), Direction(1, 0))
    with RobotNetwork(_config(cluster_netns, profile)) as net:
        assert _round_trips(net, 20) == [None] * 20
    assert net.link_stats["uplink"]["dropped"] >= 20
    assert net.link_stats["downlink"]["admitted"] == 0


def test_a_cluster_side_with_a_default_route_is_refused(cluster_netns: str) -> None:
    subprocess.run(
        in_netns(cluster_netns, ["ip", "route", "add", "default", "dev", "lo"]), check=True
    )
    net = RobotNetwork(_config(cluster_netns, LinkProfile()))
    with pytest.raises(RobotNetworkError, match="default route"):
        net.up()
    assert net.leftovers() == []


def test_a_name_in_use_is_refused_and_left_alone(cluster_netns: str) -> None:
    net = RobotNetwork(RobotNetConfig(name=cluster_netns + "x", cluster_netns=cluster_netns))
    subprocess.run(["ip", "netns", "add", net.config.name], check=True)
    try:
        with pytest.raises(RobotNetworkError, match="exists already"):
            net.up()
        assert (NETNS_DIR / net.config.name).exists()
    finally:
        subprocess.run(["ip", "netns", "del", net.config.name], check=False)


def test_the_cluster_side_can_be_a_process_namespace_by_path() -> None:
    holder = subprocess.Popen(["unshare", "-n", "sleep", "60"])
    try:
        path = f"/proc/{holder.pid}/ns/net"
        deadline = 50
        while deadline and os.readlink(path) == os.readlink("/proc/self/ns/net"):
            deadline -= 1
            subprocess.run(["sleep", "0.1"], check=True)
        subprocess.run(in_netns(path, ["ip", "link", "set", "lo", "up"]), check=True)
        config = RobotNetConfig(name=f"t-rob-{uuid.uuid4().hex[:6]}", cluster_netns=path)
        with RobotNetwork(config) as net:
            links = subprocess.run(
                in_netns(path, ["ip", "-o", "link"]), capture_output=True, text=True, check=True
            ).stdout
            assert f"{config.cluster_veth}@" in links
        assert net.leftovers() == []
    finally:
        holder.kill()
        holder.wait()
    with pytest.raises(RobotNetworkError, match="does not exist"):
        RobotNetwork(RobotNetConfig(cluster_netns="/proc/999999999/ns/net"))

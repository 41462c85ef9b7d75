"""The local cluster's DDS settings: one discovery server address, the bridge network's config."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import yaml

from cnmpc_fleet.ros.dds_env import PROFILES_ENV
from local_cluster import node, node_discovery


def test_the_chart_values_and_the_fleets_name_the_same_discovery_server() -> None:
    values = yaml.safe_load(node_discovery.VALUES.read_text())
    chart = yaml.safe_load((node_discovery.CHART / "values.yaml").read_text())
    port = values["discovery"].get("port", chart["discovery"]["port"])
    assert f"{values['discovery']['host']}:{port}" == node_discovery.DISCOVERY_SERVER
    assert values["discovery"]["nodeSelector"] == {node.NODE_LABEL: node.NODE_LABEL_VALUE}
    assert "discovery" not in values["fleet"]["spec"]["pods"], "the chart gives it the address"


def test_a_client_environment_replaces_the_loopback_profile() -> None:
    before = {PROFILES_ENV: "/some/profile.xml", "ROS_DOMAIN_ID": "37", "PATH": "/bin"}
    env = node_discovery.client_env(before)
    assert env["ROS_DISCOVERY_SERVER"] == node_discovery.DISCOVERY_SERVER
    assert env["FASTDDS_BUILTIN_TRANSPORTS"] == "UDPv4"
    assert env["ROS_DOMAIN_ID"] == node_discovery.POD_DOMAIN
    assert PROFILES_ENV not in env and env["PATH"] == "/bin"
    assert before[PROFILES_ENV] == "/some/profile.xml", "the caller's mapping is left alone"


def test_the_bridge_network_keeps_its_state_under_the_node_dir(tmp_path: Path) -> None:
    paths = node.NodePaths.of(tmp_path)
    (bridge,) = node.pod_network(paths)["plugins"]  # type: ignore[misc]
    assert bridge["type"] == "bridge" and bridge["ipMasq"] is False
    assert Path(bridge["ipam"]["dataDir"]).is_relative_to(paths.root)
    assert bridge["ipam"]["ranges"] == [[{"subnet": node.POD_SUBNET}]]
    assert "netns_mounts_under_state_dir = true" in node.containerd_config(paths)


def test_the_client_environment_is_restored(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(PROFILES_ENV, "/some/profile.xml")
    monkeypatch.delenv("ROS_DISCOVERY_SERVER", raising=False)
    with node_discovery.client_environment():
        assert os.environ["ROS_DISCOVERY_SERVER"] == node_discovery.DISCOVERY_SERVER
        assert PROFILES_ENV not in os.environ
    assert os.environ[PROFILES_ENV] == "/some/profile.xml"
    assert "ROS_DISCOVERY_SERVER" not in os.environ

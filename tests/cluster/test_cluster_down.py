"""`fleet cluster down` of a cluster whose real node runs pods leaves nothing behind.

A second local cluster in its own state dir (its own namespaces, so it shares nothing with
the session's) runs two pods of the sandbox image on the real node, one on the host network
and one on the bridge network; then `down` must leave no process in its network namespace,
no cgroup, no mount, no network namespace and no directory. Driven through the CLI in child
processes: `up` joins the calling process to the new cluster's network namespace.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from local_cluster import cpu_weights, netns
from local_cluster import node as real_node

pytestmark = [pytest.mark.cluster, pytest.mark.slow]
FLEET = Path(sys.executable).with_name("fleet")
HOST_PIDS = Path("/proc")


def pause_pod(name: str, host_network: bool) -> dict[str, Any]:
    return {
        "apiVersion": "v1",
        "kind": "Pod",
        "metadata": {"name": name, "namespace": "default"},
        "spec": {
            "hostNetwork": host_network,
            "nodeSelector": {real_node.NODE_LABEL: real_node.NODE_LABEL_VALUE},
            "tolerations": [
                {
                    "key": real_node.NODE_LABEL,
                    "operator": "Equal",
                    "value": real_node.NODE_LABEL_VALUE,
                    "effect": "NoSchedule",
                }
            ],
            "terminationGracePeriodSeconds": 0,
            "containers": [
                {"name": "pause", "image": real_node.SANDBOX_IMAGE, "imagePullPolicy": "Never"}
            ],
        },
    }


def fleet(state: Path, *args: str, input: str | None = None) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "CNMPC_FLEET_STATE": str(state)}
    done = subprocess.run(
        [str(FLEET), *args],
        input=input,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert done.returncode == 0, f"fleet {' '.join(args)}: {done.stdout}\n{done.stderr}"
    return done


def mounts_under(path: Path) -> list[str]:
    """Mount points under ``path`` in any mount namespace still alive on the host."""
    found = set()
    for entry in HOST_PIDS.iterdir():
        if not entry.name.isdigit():
            continue
        try:
            lines = (entry / "mountinfo").read_text().splitlines()
        except OSError:
            continue
        found.update(line.split()[4] for line in lines if line.split()[4].startswith(str(path)))
    return sorted(found)


@pytest.fixture
def short_dir() -> Iterator[Path]:
    """A state dir with a short path: the kubelet's unix sockets must fit 108 bytes."""
    path = Path(tempfile.mkdtemp(prefix="cnmpc-down-", dir="/tmp"))
    yield path
    shutil.rmtree(path, ignore_errors=True)


def test_down_after_running_pods_leaves_nothing_behind(short_dir: Path) -> None:
    state = short_dir / "state"
    fleet(state, "cluster", "up")
    cluster_dir = state / "cluster"
    holder = int(json.loads((cluster_dir / "state.json").read_text())["holder"])
    namespaces = netns.Namespaces(holder)
    net_inode = namespaces.net_inode()
    cgroup = real_node.cgroup_root(cluster_dir)
    try:
        pods = {
            "kind": "List",
            "apiVersion": "v1",
            "items": [pause_pod("on-host", True), pause_pod("on-bridge", False)],
        }
        fleet(state, "cluster", "exec", "--", "kubectl", "apply", "-f", "-", input=json.dumps(pods))
        fleet(
            state,
            "cluster",
            "exec",
            "--",
            "kubectl",
            "wait",
            "--for=condition=Ready",
            "pod/on-host",
            "pod/on-bridge",
            "--timeout=180s",
        )
        listed = json.loads(
            fleet(state, "cluster", "exec", "--", "kubectl", "get", "pods", "-o", "json").stdout
        )
        ips = {p["metadata"]["name"]: p["status"]["podIP"] for p in listed["items"]}
        assert ips["on-host"] == real_node.NODE_IP
        assert ips["on-bridge"].startswith(real_node.POD_SUBNET.rsplit(".", 2)[0])
        assert len(netns.processes_in(namespaces)) > 5, "the pods and the node's processes run"
        assert Path("/sys/fs/cgroup/cpu", cgroup.lstrip("/")).exists()
        components = json.loads((cluster_dir / "state.json").read_text())["components"]
        for name, entry in components.items():  # each in its part's cgroup, with its weight
            role = cpu_weights.COMPONENT_ROLES[name]
            group = cpu_weights.group(cluster_dir, role, os.nice(0))
            assert f"cpu:{group.name}\n" in Path(f"/proc/{entry['pid']}/cgroup").read_text()
            assert cpu_weights.shares_of(group) == group.shares, name
        assert cpu_weights.shares_of(cpu_weights.group(cluster_dir, "pods", 0)) == (
            cpu_weights.group(cluster_dir, "pods", os.nice(0)).shares
        )
    finally:
        fleet(state, "cluster", "down")
    assert not _alive(holder), "the namespace holder is gone"
    left_in_namespace = [
        pid
        for pid in (int(p.name) for p in HOST_PIDS.iterdir() if p.name.isdigit())
        if _net_inode(pid) == net_inode and _alive(pid)
    ]
    assert left_in_namespace == [], "processes left in the cluster's network namespace"
    assert [h for h in Path("/sys/fs/cgroup").iterdir() if (h / cgroup.lstrip("/")).exists()] == []
    for role in ("node", "control"):
        assert cpu_weights.shares_of(cpu_weights.group(cluster_dir, role, 0)) is None, role
    assert mounts_under(state) == [], "mounts of the cluster left behind"
    assert not cluster_dir.exists(), "the cluster's state directory is gone"


def _net_inode(pid: int) -> int | None:
    try:
        return os.stat(f"/proc/{pid}/ns/net").st_ino
    except OSError:
        return None


def _alive(pid: int) -> bool:
    """The process exists and is not a zombie (one the host's init has not reaped yet)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] not in ("Z", "X")

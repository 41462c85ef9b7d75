"""The local cluster acts like a real one: scheduling, kwok pods, GC, RBAC, a private network."""

from __future__ import annotations

import ipaddress
import json
import os
import subprocess
import time
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, TypeVar

import pytest

from local_cluster import local, netns
from local_cluster import node as real_node
from local_cluster.handle import KubeCluster

pytestmark = pytest.mark.cluster

T = TypeVar("T")

IMAGE = "cnmpc-fleet.invalid/never-pulled:0"  # kwok runs no containers, so nothing pulls it
EXPECTED_NODES = {
    "worker-1": {"cpu": "32", "memory": "460Gi", "pods": "110", "role": "controllers"},
    "worker-2": {"cpu": "16", "memory": "32Gi", "pods": "110", "role": "controllers"},
    "worker-3": {"cpu": "4", "memory": "8Gi", "pods": "110", "role": "system"},
}


def wait_for(probe: Callable[[], T | None], timeout: float = 60, what: str = "condition") -> T:
    """Poll ``probe`` until it returns something other than None or False."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = probe()
        if value is not None and value is not False:
            return value
        time.sleep(0.5)
    raise AssertionError(f"timed out after {timeout}s waiting for {what}")


@pytest.fixture(scope="module")
def namespace(kube_cluster: KubeCluster) -> Iterator[str]:
    """A throw-away namespace, deleted (without waiting) after the module."""
    name = f"cluster-test-{uuid.uuid4().hex[:8]}"
    kube_cluster.kubectl("create", "namespace", name)
    wait_for(
        lambda: (
            kube_cluster.kubectl(
                "get", "serviceaccount", "default", "-n", name, check=False
            ).returncode
            == 0
        ),
        what=f"default ServiceAccount in {name}",
    )
    yield name
    kube_cluster.kubectl("delete", "namespace", name, "--wait=false", check=False)


def pod_manifest(name: str, namespace: str, cpu: str) -> dict[str, Any]:
    return {
        "apiVersion": "v1",
        "kind": "Pod",
        "metadata": {"name": name, "namespace": namespace},
        "spec": {
            "containers": [
                {"name": "main", "image": IMAGE, "resources": {"requests": {"cpu": cpu}}}
            ]
        },
    }


def apply(kube_cluster: KubeCluster, manifest: dict[str, Any]) -> None:
    kube_cluster.kubectl("apply", "-f", "-", input=json.dumps(manifest))


def condition(obj: dict[str, Any], kind: str) -> dict[str, Any] | None:
    return next((c for c in obj.get("status", {}).get("conditions", []) if c["type"] == kind), None)


def test_server_reports_stamped_version(kube_cluster: KubeCluster) -> None:
    version = kube_cluster.kubectl_json("version")
    assert version["serverVersion"]["gitVersion"] == "v1.35.4"
    assert version["clientVersion"]["gitVersion"] == "v1.35.4"


def test_three_table_one_nodes_with_allocatable(kube_cluster: KubeCluster) -> None:
    nodes = {n["metadata"]["name"]: n for n in kube_cluster.kubectl_json("get", "nodes")["items"]}
    assert set(nodes) == {*EXPECTED_NODES, real_node.NODE_NAME}
    for name, want in EXPECTED_NODES.items():
        node = nodes[name]
        allocatable = node["status"]["allocatable"]
        assert (allocatable["cpu"], allocatable["memory"], allocatable["pods"]) == (
            want["cpu"],
            want["memory"],
            want["pods"],
        )
        assert node["metadata"]["annotations"]["kwok.x-k8s.io/node"] == "fake"
        assert node["metadata"]["labels"]["type"] == "kwok"
        assert node["metadata"]["labels"]["cnmpc-fleet.io/role"] == want["role"]
        assert not node["spec"].get("taints")
        assert condition(node, "Ready")["status"] == "True"  # type: ignore[index]


def test_deployment_pods_are_scheduled_running_and_ready(
    kube_cluster: KubeCluster, namespace: str
) -> None:
    labels = {"app": "cpu-one"}
    template = pod_manifest("unused", namespace, "1")
    apply(
        kube_cluster,
        {
            "apiVersion": "apps/v1",
            "kind": "Deployment",
            "metadata": {"name": "cpu-one", "namespace": namespace},
            "spec": {
                "replicas": 2,
                "selector": {"matchLabels": labels},
                "template": {"metadata": {"labels": labels}, "spec": template["spec"]},
            },
        },
    )
    kube_cluster.kubectl(
        "rollout", "status", "deployment/cpu-one", "-n", namespace, "--timeout=90s", timeout=100
    )
    pods = kube_cluster.kubectl_json("get", "pods", "-n", namespace, "-l", "app=cpu-one")["items"]
    assert len(pods) == 2
    for pod in pods:
        assert pod["status"]["phase"] == "Running"
        assert condition(pod, "Ready")["status"] == "True"  # type: ignore[index]
        assert pod["spec"]["nodeName"] in EXPECTED_NODES
    pod_names = {pod["metadata"]["name"] for pod in pods}

    def scheduled_events() -> list[dict[str, Any]] | None:
        events = kube_cluster.kubectl_json(
            "get", "events", "-n", namespace, "--field-selector", "reason=Scheduled"
        )["items"]
        mine = [e for e in events if e["involvedObject"]["name"] in pod_names]
        return mine if len(mine) == len(pod_names) else None

    schedulers = {
        e.get("reportingComponent") or e["source"].get("component")
        for e in wait_for(scheduled_events, what="Scheduled events of both pods")
    }
    assert schedulers == {"default-scheduler"}


def scheduled_node(kube_cluster: KubeCluster, namespace: str, name: str) -> str | None:
    pod = kube_cluster.kubectl_json("get", "pod", name, "-n", namespace)
    return pod["spec"].get("nodeName") or None


def test_twenty_cpu_pod_fits_only_worker_one(kube_cluster: KubeCluster, namespace: str) -> None:
    apply(kube_cluster, pod_manifest("cpu-twenty", namespace, "20"))
    node = wait_for(
        lambda: scheduled_node(kube_cluster, namespace, "cpu-twenty"), what="cpu-twenty scheduled"
    )
    assert node == "worker-1"
    kube_cluster.kubectl(
        "wait", "pod/cpu-twenty", "-n", namespace, "--for=condition=Ready", "--timeout=60s"
    )


def test_hundred_cpu_pod_stays_pending_unschedulable(
    kube_cluster: KubeCluster, namespace: str
) -> None:
    apply(kube_cluster, pod_manifest("cpu-hundred", namespace, "100"))

    def unschedulable() -> dict[str, Any] | None:
        pod = kube_cluster.kubectl_json("get", "pod", "cpu-hundred", "-n", namespace)
        found = condition(pod, "PodScheduled")
        return pod if found and found.get("reason") == "Unschedulable" else None

    pod = wait_for(unschedulable, what="cpu-hundred Unschedulable")
    assert pod["status"]["phase"] == "Pending"
    assert not pod["spec"].get("nodeName")
    selector = "reason=FailedScheduling,involvedObject.name=cpu-hundred"
    events = wait_for(
        lambda: kube_cluster.kubectl_json(
            "get", "events", "-n", namespace, "--field-selector", selector
        )["items"],
        what="FailedScheduling event",
    )
    assert "Insufficient cpu" in events[0]["message"]


def test_garbage_collector_deletes_dependents(kube_cluster: KubeCluster, namespace: str) -> None:
    kube_cluster.kubectl("create", "configmap", "owner", "-n", namespace)
    owner = kube_cluster.kubectl_json("get", "configmap", "owner", "-n", namespace)
    apply(
        kube_cluster,
        {
            "apiVersion": "v1",
            "kind": "ConfigMap",
            "metadata": {
                "name": "dependent",
                "namespace": namespace,
                "ownerReferences": [
                    {
                        "apiVersion": "v1",
                        "kind": "ConfigMap",
                        "name": "owner",
                        "uid": owner["metadata"]["uid"],
                    }
                ],
            },
        },
    )
    kube_cluster.kubectl("delete", "configmap", "owner", "-n", namespace)

    def dependent_gone() -> bool:
        result = kube_cluster.kubectl("get", "configmap", "dependent", "-n", namespace, check=False)
        return result.returncode != 0 and "NotFound" in result.stderr

    wait_for(dependent_gone, what="dependent ConfigMap garbage-collected")


def test_service_account_token_is_minted_and_rbac_enforced(
    kube_cluster: KubeCluster, namespace: str
) -> None:
    kube_cluster.kubectl("create", "serviceaccount", "probe", "-n", namespace)
    token = kube_cluster.kubectl("create", "token", "probe", "-n", namespace).stdout.strip()
    as_probe = [
        str(kube_cluster.info.kubectl),
        f"--server={kube_cluster.info.server}",
        f"--certificate-authority={kube_cluster.info.state_dir / 'pki' / 'ca.crt'}",
        f"--token={token}",
    ]
    no_kubeconfig = {**os.environ, "KUBECONFIG": "/dev/null"}

    def run(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [*as_probe, *args], capture_output=True, text=True, env=no_kubeconfig, timeout=30
        )

    whoami = json.loads(run("auth", "whoami", "-o", "json").stdout)
    assert whoami["status"]["userInfo"]["username"] == f"system:serviceaccount:{namespace}:probe"
    assert run("auth", "can-i", "list", "secrets", "-n", namespace).stdout.strip() == "no"
    denied = run("get", "secrets", "-n", namespace)
    assert denied.returncode != 0 and "Forbidden" in denied.stderr


def _socket_inodes(pid: int) -> set[str]:
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[len("socket:[") : -1])
    return inodes


def _decode_address(hex_address: str) -> tuple[str, int]:
    """Decode /proc/net/{tcp,udp}[6] ``ADDR:PORT`` (little-endian words) into text."""
    address, port = hex_address.split(":")
    raw = bytes.fromhex(address)
    words = b"".join(raw[i : i + 4][::-1] for i in range(0, len(raw), 4))
    if len(words) == 4:
        return ".".join(str(b) for b in words), int(port, 16)
    return ":".join(words[i : i + 2].hex() for i in range(0, 16, 2)), int(port, 16)


def _listening_sockets() -> dict[str, tuple[str, int]]:
    """inode -> local address for every listening TCP socket and every bound UDP socket."""
    found = {}
    for table in ("tcp", "tcp6", "udp", "udp6"):
        for line in Path(f"/proc/net/{table}").read_text().splitlines()[1:]:
            fields = line.split()
            if table.startswith("tcp") and fields[3] != "0A":
                continue
            found[fields[9]] = _decode_address(fields[1])
    return found


def test_every_component_listens_only_inside_the_private_loopback_namespace(
    kube_cluster: KubeCluster,
) -> None:
    """Each component is in the cluster's network namespace, which has ``lo`` and, once a
    pod ran on the pod network (``pods.network: pod``, e.g. the real-node hot-standby test),
    the node's CNI bridge and its pods' veths: nothing that leads out of the namespace."""
    namespaces = kube_cluster.info.namespaces
    net_inode = namespaces.net_inode()
    links = subprocess.run(["ip", "-j", "link"], capture_output=True, text=True, check=True)
    outside = [
        link["ifname"]
        for link in json.loads(links.stdout)
        if link["ifname"] not in ("lo", real_node.BRIDGE) and link.get("master") != real_node.BRIDGE
    ]
    assert outside == [], f"links other than lo and the pod bridge: {outside}"
    assert netns.in_network(namespaces)
    on_lo = {"127.0.0.1", real_node.NODE_IP, local.SERVICE_IP, "0.0.0.0", "::", "::1"}
    listening = _listening_sockets()
    for name in local.COMPONENTS:
        pid = kube_cluster.info.pids[name]
        assert os.stat(f"/proc/{pid}/ns/net").st_ino == net_inode, f"{name} is outside"
        addresses = [listening[inode] for inode in _socket_inodes(pid) if inode in listening]
        if name != "containerd":  # containerd serves a unix socket only
            assert addresses, f"{name} listens on nothing"
        for host, port in addresses:
            address = str(ipaddress.ip_address(host))
            assert address in on_lo, f"{name} (pid {pid}) listens on {address}:{port}"


def test_up_again_reuses_running_cluster(kube_cluster: KubeCluster) -> None:
    started = time.monotonic()
    again = local.up(kube_cluster.info.state_dir, progress=lambda line: None)
    assert not again.started
    assert again.pids == kube_cluster.info.pids
    assert time.monotonic() - started < 5

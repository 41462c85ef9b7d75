"""The operator's CNMPC pods on the real node: Ready through their real probes.

The kubelet runs the project's image (built by `make image`, imported at the module start)
in containerd, the node's DDS discovery server among the pods (on the host network at the
node's IP). This test plays the proxy: it publishes the agents' odometry on DDS, a client of
that server like the pods, so every sample crosses from one participant to another only
because the discovery server introduced them.
"""

from __future__ import annotations

import ipaddress
import os
import re
import signal
import threading
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from datetime import datetime
from pathlib import Path
from typing import Any

import pytest
from operator_support import (
    OperatorProcess,
    apply_fleet,
    condition,
    fleet_status,
    new_namespace,
    wait_until,
)
from real_node_support import (
    ROOT,
    container_cgroup,
    is_ready,
    odometry_flowing,
    pod_agents,
    pod_port,
    pods,
    put_image_on_node,
    real_fleet_spec,
)

from fleet_operator.capacity import parse_quantity
from local_cluster import node as real_node
from local_cluster import node_discovery
from local_cluster.handle import KubeCluster

pytestmark = [pytest.mark.cluster, pytest.mark.slow]
START_SECONDS = 180
"""A pod's container starts the Python CNMPC under a CPU limit of a fraction of a core."""
GROW_PORTS = 18200
"""The scaling Fleet's pods.httpPort: the module's two-agent Fleet holds 18002/18003."""
BRIDGED_PORT = 18400
"""The bridge-network Fleet's pods.httpPort (its pods have their own IPs; unique anyway)."""


@pytest.fixture(scope="module")
def cluster(kube_cluster: KubeCluster) -> Iterator[KubeCluster]:
    """The cluster with the image on the node and the node's discovery server running."""
    kube_cluster.kubectl("apply", "-f", str(ROOT / "deploy/crds"))
    kube_cluster.wait_established()
    put_image_on_node(kube_cluster)
    namespace = new_namespace(kube_cluster)
    node_discovery.start(kube_cluster.info, namespace, timeout=START_SECONDS)
    yield kube_cluster
    node_discovery.stop(kube_cluster.info, namespace)
    kube_cluster.kubectl("delete", "namespace", namespace, "--wait=false", check=False)


def running_operator(cluster: KubeCluster, namespace: str, log: Path) -> Iterator[OperatorProcess]:
    process = OperatorProcess(cluster.kubeconfig, namespace, log).start()
    yield process
    process.stop()
    print(process.log())


@pytest.fixture(scope="module")
def two_agents(
    cluster: KubeCluster, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[tuple[str, dict[str, Any]]]:
    """A Fleet of two agents (one CNMPC) on the real node, its operator, and the Running pod."""
    namespace = new_namespace(cluster)
    log = tmp_path_factory.mktemp("operator") / "operator.log"
    operator = running_operator(cluster, namespace, log)
    next(operator)
    apply_fleet(cluster, namespace, "pair", real_fleet_spec(2))

    def running() -> dict[str, Any] | None:
        found = [p for p in pods(cluster, namespace) if p["status"].get("phase") == "Running"]
        return found[0] if found else None

    pod = wait_until(running, START_SECONDS, "the CNMPC pod Running")
    yield namespace, pod
    with pytest.raises(StopIteration):
        next(operator)
    cluster.kubectl("delete", "namespace", namespace, "--wait=false", check=False)


def get(url: str) -> int:
    """HTTP status of a GET, 0 when nothing listens."""
    try:
        with urllib.request.urlopen(url, timeout=3) as response:
            return int(response.status)
    except urllib.error.HTTPError as err:
        return int(err.code)
    except OSError:
        return 0


def test_the_real_node_takes_only_pods_that_ask_for_it(cluster: KubeCluster) -> None:
    node = cluster.kubectl_json("get", "node", real_node.NODE_NAME)
    assert node["metadata"]["labels"][real_node.NODE_LABEL] == real_node.NODE_LABEL_VALUE
    assert {"key": real_node.NODE_LABEL, "value": "real", "effect": "NoSchedule"} in [
        {k: t[k] for k in ("key", "value", "effect")} for t in node["spec"]["taints"]
    ]
    addresses = {a["type"]: a["address"] for a in node["status"]["addresses"]}
    assert addresses["InternalIP"] == real_node.NODE_IP
    assert node["status"]["nodeInfo"]["containerRuntimeVersion"].startswith("containerd://")


def test_probes_bind_the_pod_ip_and_ready_waits_for_odometry(
    cluster: KubeCluster, two_agents: tuple[str, dict[str, Any]]
) -> None:
    """Regression: the CNMPC bound 127.0.0.1:8080, so no kubelet probe could ever reach it."""
    namespace, pod = two_agents
    assert pod["spec"]["nodeName"] == real_node.NODE_NAME
    env = {e["name"]: e.get("value") for e in pod["spec"]["containers"][0]["env"]}
    assert env["ROS_DISCOVERY_SERVER"] == node_discovery.DISCOVERY_SERVER
    ip, port = pod["status"]["podIP"], pod_port(pod)
    assert ip == real_node.NODE_IP  # host network: the pod's IP is the node's
    wait_until(lambda: get(f"http://{ip}:{port}/healthz") == 200, START_SECONDS, "/healthz")
    assert get(f"http://127.0.0.1:{port}/healthz") == 0, "probes must not bind loopback"
    assert get(f"http://{ip}:{port}/readyz") == 503, "ready before any odometry"
    assert not is_ready(
        cluster.kubectl_json("-n", namespace, "get", "pod", pod["metadata"]["name"])
    )
    with odometry_flowing(range(1, 3)):
        wait_until(
            lambda: is_ready(
                cluster.kubectl_json("-n", namespace, "get", "pod", pod["metadata"]["name"])
            ),
            120,
            "the kubelet's readiness probe to pass once odometry flows",
        )
        assert get(f"http://{ip}:{port}/readyz") == 200
        status = wait_until(
            lambda: (
                (s := fleet_status(cluster, namespace, "pair")).get("readyControllers") == 1 and s
            ),
            60,
            "the Fleet to count its controller ready",
        )
        assert condition(status, "Ready")["status"] == "True"


def test_the_image_s_controller_runs_its_rollouts_compiled(
    cluster: KubeCluster, two_agents: tuple[str, dict[str, Any]]
) -> None:
    """The image compiles sqp-corridor's rollouts and its per-iteration kernel (condense.c) at
    build time (Dockerfile, `cnmpc_node.native`): its pod says so in its start-up log and in
    ``/metrics``, not ``fallback`` (CasADi's VM and numpy); and it solves its QPs with the DAQP
    the builder rebuilt for x86-64-v3."""
    namespace, pod = two_agents
    ip, port = pod["status"]["podIP"], pod_port(pod)

    def metrics() -> str | None:
        try:
            with urllib.request.urlopen(f"http://{ip}:{port}/metrics", timeout=3) as response:
                return str(response.read().decode())
        except OSError:
            return None

    text = wait_until(metrics, START_SECONDS, "the pod's /metrics")
    gauge = re.search(r'^cnmpc_compiled_rollouts\{controller="[^"]+"\} (\d+)$', text, re.M)
    assert gauge is not None, text
    logs = cluster.kubectl("-n", namespace, "logs", pod["metadata"]["name"]).stdout
    (line,) = [line for line in logs.splitlines() if "cnmpc_node: rollouts: " in line]
    assert "rollouts: compiled; compiled from /opt/venv/share/cnmpc-fleet/native: " in line, line
    assert "rollout_jacobians_20" in line and "rollout_20" in line and "condense" in line, line
    assert gauge.group(1) == "1", line
    # the image's builder rebuilt DAQP for x86-64-v3 (--require), and this node's CPU runs it
    (qp,) = [line for line in logs.splitlines() if "cnmpc_node: qp solver: " in line]
    assert "qp solver: daqp package (x86-64-v3 build)" in qp, qp


def test_the_discovery_server_is_a_pod_on_the_nodes_host_network(cluster: KubeCluster) -> None:
    listed = cluster.kubectl_json(
        "get", "pods", "-A", "-l", "app.kubernetes.io/name=cnmpc-fleet-discovery"
    )["items"]
    (server,) = [p for p in listed if p["status"].get("phase") == "Running"]
    assert server["spec"]["nodeName"] == real_node.NODE_NAME
    assert server["spec"]["hostNetwork"] is True
    assert f"{server['status']['podIP']}:11811" == node_discovery.DISCOVERY_SERVER


def test_a_bridge_network_controller_is_ready_through_the_discovery_server(
    cluster: KubeCluster, tmp_path: Path
) -> None:
    """``pods.network: pod``: the CNMPC pod has its own network namespace on the node's bridge
    (CNI bridge + host-local IPAM), reaches the discovery server at the node's IP through its
    gateway, gets this test's odometry across the bridge and is Ready through its probe."""
    namespace = new_namespace(cluster)
    operator = running_operator(cluster, namespace, tmp_path / "operator.log")
    next(operator)
    try:
        apply_fleet(cluster, namespace, "bridged", real_fleet_spec(2, BRIDGED_PORT, "pod"))

        def running() -> dict[str, Any] | None:
            found = [p for p in pods(cluster, namespace) if p["status"].get("phase") == "Running"]
            return found[0] if found else None

        pod = wait_until(running, START_SECONDS, "the bridge-network CNMPC pod Running")
        assert not pod["spec"].get("hostNetwork")
        ip, port = pod["status"]["podIP"], pod_port(pod)
        assert ipaddress.ip_address(ip) in ipaddress.ip_network(real_node.POD_SUBNET)
        assert port == BRIDGED_PORT and "hostPort" not in pod["spec"]["containers"][0]["ports"][0]
        wait_until(lambda: get(f"http://{ip}:{port}/healthz") == 200, START_SECONDS, "/healthz")
        assert get(f"http://{real_node.NODE_IP}:{port}/healthz") == 0, "its own network"
        assert get(f"http://{ip}:{port}/readyz") == 503, "ready before any odometry"
        name = pod["metadata"]["name"]
        with odometry_flowing(range(1, 3)):
            wait_until(
                lambda: is_ready(cluster.kubectl_json("-n", namespace, "get", "pod", name)),
                120,
                "the kubelet's readiness probe to pass once odometry crosses the bridge",
            )
            status = wait_until(
                lambda: (
                    (s := fleet_status(cluster, namespace, "bridged")).get("readyControllers") == 1
                    and s
                ),
                60,
                "the Fleet to count its controller ready",
            )
        assert condition(status, "Ready")["status"] == "True"
    finally:
        with pytest.raises(StopIteration):
            next(operator)
        cluster.kubectl("delete", "namespace", namespace, "--wait=false", check=False)


def test_eq_1_2_requests_and_limits_are_the_containers_cgroup(
    cluster: KubeCluster, two_agents: tuple[str, dict[str, Any]]
) -> None:
    namespace, pod = two_agents
    pod = cluster.kubectl_json("-n", namespace, "get", "pod", pod["metadata"]["name"])
    entry = fleet_status(cluster, namespace, "pair")["controllers"][0]
    cpu = container_cgroup("cpu", pod, cluster)
    memory = container_cgroup("memory", pod, cluster)
    period = int((cpu / "cpu.cfs_period_us").read_text())
    quota = int((cpu / "cpu.cfs_quota_us").read_text())
    limit_cores = parse_quantity(entry["limits"]["cpu"])
    request_cores = parse_quantity(entry["requests"]["cpu"])
    assert quota == round(limit_cores * period)
    assert int((cpu / "cpu.shares").read_text()) == int(request_cores * 1024)
    limit_bytes = int((memory / "memory.limit_in_bytes").read_text())
    assert limit_bytes == parse_quantity(entry["limits"]["memory"])
    assert entry["limits"]["cpu"] == "440m"  # Eq. 1b for 2 agents: a*s + cpuMax, s = 2


def container_pids(pod: dict[str, Any], cluster: KubeCluster) -> list[int]:
    procs = container_cgroup("pids", pod, cluster) / "cgroup.procs"
    return [int(pid) for pid in procs.read_text().split()]


def test_a_sigkilled_controller_is_restarted_and_the_fleet_says_so(
    cluster: KubeCluster, two_agents: tuple[str, dict[str, Any]]
) -> None:
    namespace, pod = two_agents
    name = pod["metadata"]["name"]
    with odometry_flowing(range(1, 3)):
        live = wait_until(
            lambda: (
                (p := cluster.kubectl_json("-n", namespace, "get", "pod", name))
                and is_ready(p)
                and p
            ),
            120,
            "the controller Ready",
        )
        before = live["status"]["containerStatuses"][0]["restartCount"]
        seen_unready = threading.Event()
        stop = threading.Event()

        def watch_fleet() -> None:
            while not stop.wait(0.2):
                if fleet_status(cluster, namespace, "pair").get("readyControllers") == 0:
                    seen_unready.set()

        watcher = threading.Thread(target=watch_fleet, daemon=True)
        watcher.start()
        for pid in container_pids(live, cluster):
            os.kill(pid, signal.SIGKILL)
        try:
            again = wait_until(
                lambda: (
                    (p := cluster.kubectl_json("-n", namespace, "get", "pod", name))
                    and p["status"]["containerStatuses"][0]["restartCount"] > before
                    and is_ready(p)
                    and p
                ),
                START_SECONDS,
                "the kubelet to restart the container and the probe to pass again",
            )
            status = wait_until(
                lambda: (
                    (s := fleet_status(cluster, namespace, "pair"))
                    and s.get("readyControllers") == 1
                    and s["controllers"][0].get("restarts", 0) > before
                    and s
                ),
                60,
                "the Fleet to report the restart and the controller ready again",
            )
        finally:
            stop.set()
            watcher.join(timeout=5)
    assert again["metadata"]["uid"] == live["metadata"]["uid"], "same pod, restarted in place"
    assert seen_unready.is_set(), "the Fleet never reported the controller down"
    assert condition(status, "Ready")["status"] == "True"


def test_scale_4_7_10_removes_old_pods_only_after_the_new_ones_are_ready(
    cluster: KubeCluster, tmp_path: Path
) -> None:
    namespace = new_namespace(cluster)
    operator = running_operator(cluster, namespace, tmp_path / "operator.log")
    next(operator)
    snapshots: list[tuple[float, list[dict[str, Any]]]] = []
    stop = threading.Event()

    def record() -> None:
        while not stop.wait(0.25):
            snapshots.append((time.time(), pods(cluster, namespace)))

    def converged(agents: int) -> bool:
        status = fleet_status(cluster, namespace, "grow")
        return (
            status.get("agents") == agents
            and status.get("readyControllers") == status.get("controllerCount")
            and condition(status, "Ready").get("status") == "True"
        )

    recorder = threading.Thread(target=record, daemon=True)
    try:
        with odometry_flowing(range(1, 11)):
            apply_fleet(cluster, namespace, "grow", real_fleet_spec(4, GROW_PORTS))
            wait_until(lambda: converged(4), 2 * START_SECONDS, "4 agents ready")
            recorder.start()
            for agents in (7, 10):
                apply_fleet(cluster, namespace, "grow", real_fleet_spec(agents, GROW_PORTS))
                wait_until(lambda a=agents: converged(a), 2 * START_SECONDS, f"{agents} ready")
            time.sleep(3)  # let the replaced pods finish terminating
            # The last look is taken while odometry still flows: without it a pod turns
            # unready within READY_LOST_AFTER steps (and closing the publisher takes longer).
            stop.set()
            recorder.join(timeout=10)
    finally:
        stop.set()
        if recorder.is_alive():
            recorder.join(timeout=5)
        with pytest.raises(StopIteration):
            next(operator)
        cluster.kubectl("delete", "namespace", namespace, "--wait=false", check=False)
    violations = make_before_break_violations(snapshots)
    assert not violations, "\n".join(violations)
    final = [p for p in snapshots[-1][1] if not p["metadata"].get("deletionTimestamp")]
    assert sorted(pod_agents(p) for p in final) == [[1, 2, 3, 4, 5], [6, 7, 8, 9, 10]]
    assert all(is_ready(p) and p["spec"]["nodeName"] == real_node.NODE_NAME for p in final)


def controller_of(pod: dict[str, Any]) -> str:
    return str(pod["metadata"]["labels"]["cnmpc.io/controller"])


def _seconds(stamp: str) -> float:
    return datetime.fromisoformat(stamp.replace("Z", "+00:00")).timestamp()


def make_before_break_violations(snapshots: list[tuple[float, list[dict[str, Any]]]]) -> list[str]:
    """Every replaced pod's deletion came after a newer pod of its controller was Ready.

    The moment of the deletion is the pod's ``deletionTimestamp`` minus its grace period;
    a successor counts from the first Ready transition any snapshot showed (the apiserver's
    stamps, one-second resolution, so one second of slack). A pod that vanished between two
    looks counts as deleted at the second look.
    """
    first_ready: dict[str, tuple[str, float]] = {}
    seen: dict[str, dict[str, Any]] = {}
    deleted_at: dict[str, float] = {}
    for at, snapshot in snapshots:
        names = {p["metadata"]["name"] for p in snapshot}
        for name in set(seen) - names - set(deleted_at):
            deleted_at[name] = at
        for pod in snapshot:
            name = pod["metadata"]["name"]
            seen[name] = pod
            meta = pod["metadata"]
            if meta.get("deletionTimestamp") and name not in deleted_at:
                grace = float(meta.get("deletionGracePeriodSeconds") or 0)
                deleted_at[name] = _seconds(meta["deletionTimestamp"]) - grace
            ready = next(
                (c for c in pod.get("status", {}).get("conditions") or [] if c["type"] == "Ready"),
                None,
            )
            if ready and ready["status"] == "True" and name not in first_ready:
                first_ready[name] = (controller_of(pod), _seconds(ready["lastTransitionTime"]))
    violations = []
    for name, when in sorted(deleted_at.items(), key=lambda item: item[1]):
        old = seen[name]
        created = _seconds(old["metadata"]["creationTimestamp"])
        successors = [
            other
            for other, (controller, ready_at) in first_ready.items()
            if other != name
            and controller == controller_of(old)
            and _seconds(seen[other]["metadata"]["creationTimestamp"]) >= created
            and ready_at <= when + 1.0
        ]
        if not successors:
            violations.append(
                f"{name} ({controller_of(old)}, agents {pod_agents(old)}) was deleted at "
                f"{when:.0f} before a newer pod of its controller was Ready "
                f"(Ready at: { {k: v for k, v in first_ready.items() if k != name} })"
            )
    return violations

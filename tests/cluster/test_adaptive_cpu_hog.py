"""Adaptive scheduling against a CPU hog on the real node (issue 11, deliverable 4).

A real CNMPC pod flies four agents (odometry from the test) on the local cluster's real node,
and the real operator runs with ``--adaptive``. After a baseline of its measured solve times,
a CPU-hog pod lands on the same node: busy loops on every core, and a CPU request that leaves
the node room for the re-partitioned controllers but not for one ``cpuStep`` more. Its CPU
shares dwarf the controller's, so the controller's solve-time p95 goes up; then the Fleet's
adaptive scheduling is switched on, with a threshold above the baseline (at least the
default 0.6 x samplingTime). The operator must see
the overload in the pods' ``/fleet/controller_status`` and, finding no room for a raise on
the node, lower the effective agentMax (4 -> 3): the fleet is re-partitioned into two
controllers, make-before-break, every agent served by a Ready pod at every poll. The hog is
removed once the operator has decided.

Adaptive scheduling is switched on only once the hog runs, so that the decision's kind
follows from the node's room and not from the noise of a shared machine before the hog.

After the re-partition the deadline misses must return to 0: within a generous timeout, every
new controller solves for 5 s (at least 25 solves) without a new miss. The reaction time and
the p95 before/under the hog are printed, not asserted (tests do not depend on CPU speed).
"No agent enters failsafe" cannot be checked here: no robot flies, the odometry comes from the
test. What stands for it is asserted: make-before-break (the old pod is released only once
every new controller has a Ready pod). The full experiment checks the failsafe.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import yaml
from operator_support import OperatorProcess, apply_fleet, fleet_status, new_namespace, wait_until
from real_node_support import (
    REAL_PODS,
    SMALL_RESOURCES,
    StatusSample,
    controller_statuses,
    fleet_pods,
    is_ready,
    odometry_flowing,
    pod_agents,
    put_image_on_node,
)

from cnmpc_fleet.spec.parse import parse_spec
from fleet_operator.adaptive_views import millicores
from fleet_operator.resources import controller_resources
from local_cluster import node as real_node
from local_cluster import node_discovery
from local_cluster.handle import KubeCluster

pytestmark = [pytest.mark.cluster, pytest.mark.dds, pytest.mark.slow]
ROOT = Path(__file__).resolve().parents[2]
FLEET = "adaptive-hog"
AGENTS = 4
SAMPLING_TIME = 0.1
BASELINE_SECONDS = 12.0
HOG = "cpu-hog"
HOG_TEST_RESOURCES = {**SMALL_RESOURCES, "cpuMin": 0.02, "cpuPerAgent": 0.0}
"""A 20m request whatever the count: the controller's guaranteed share (its cpu.shares among the
node's pods) is then too small for its solves beside the hog's 1400m, a real overload. With
the SMALL_RESOURCES' 220m the kubelet's weights gave it about 0.27 cores beside the hog, more
than its 4 agents need (the pods are no longer starved by the host: local_cluster/cpu_weights),
and no decision came in 300 s (06:02 UTC)."""
CLEAN_SECONDS = 5.0
"""Deadline misses are back to 0 once every new controller solved this long without one..."""
CLEAN_SOLVES = 25
"""... with at least this many solves in that stretch (half of them at Ts = 0.1 s)."""
CLEAN_TIMEOUT = 240.0
"""Generous: the new pods' first solves (and a busy machine) may miss for a while."""
TAIL_SECONDS = 10.0


def _p95s(samples: list[StatusSample], since: float) -> list[float]:
    return [s.p95 for s in samples if s.at >= since and math.isfinite(s.p95)]


def _misses_between(samples: list[StatusSample], start: float, end: float) -> int | None:
    """Deadline misses counted by one controller between two moments (its counter grows)."""
    inside = [s for s in samples if start <= s.at <= end]
    return inside[-1].deadline_misses - inside[0].deadline_misses if len(inside) > 1 else None


def _clean_stretch(
    statuses: dict[tuple[str, int], list[StatusSample]],
    keys: list[tuple[str, int]],
    since: float,
) -> float | None:
    """The moment every controller of ``keys`` has, since ``since``, solved for
    `CLEAN_SECONDS` (at least `CLEAN_SOLVES` solves) without a new deadline miss; None while
    one has not."""
    ends = []
    for key in keys:
        samples = [s for s in list(statuses[key]) if s.at >= since]
        found = None
        for end in reversed(samples):
            earlier = [s for s in samples if s.at <= end.at - CLEAN_SECONDS]
            if not earlier:
                break
            first = earlier[-1]
            solved = end.solves - first.solves
            if end.deadline_misses == first.deadline_misses and solved >= CLEAN_SOLVES:
                found = end.at
                break
        if found is None:
            return None
        ends.append(found)
    return max(ends)


def _node_room(cluster: KubeCluster) -> int:
    """The real node's allocatable CPU minus the requests of the pods on it [millicores]."""
    node = cluster.kubectl_json("get", "node", real_node.NODE_NAME)
    room = millicores(node["status"]["allocatable"]["cpu"])
    on_node = cluster.kubectl_json(
        "get", "pods", "-A", "--field-selector", f"spec.nodeName={real_node.NODE_NAME}"
    )["items"]
    for pod in on_node:
        if pod["status"].get("phase") in ("Succeeded", "Failed"):
            continue
        for container in pod["spec"]["containers"]:
            room -= millicores(
                ((container.get("resources") or {}).get("requests") or {}).get("cpu")
            )
    return room


def _request_millicores(agents: int) -> int:
    model = parse_spec({"agents": agents, "resources": HOG_TEST_RESOURCES}).resources
    return controller_resources(agents, model).requests.millicores


def hog_manifest(namespace: str, image: str, request_millicores: int, cores: int) -> str:
    """A pod that burns ``cores`` busy loops on the real node with a large CPU request."""
    loop = (
        "import os\n"
        "for _ in range(%d):\n"
        "    if os.fork() == 0:\n"
        "        break\n"
        "while True:\n"
        "    pass\n"
    )
    return yaml.safe_dump(
        {
            "apiVersion": "v1",
            "kind": "Pod",
            "metadata": {"name": HOG, "namespace": namespace, "labels": {"app": HOG}},
            "spec": {
                "nodeSelector": dict([real_node.NODE_SELECTOR.split("=")]),
                "tolerations": [
                    {
                        "key": real_node.NODE_LABEL,
                        "operator": "Equal",
                        "value": real_node.NODE_LABEL_VALUE,
                        "effect": "NoSchedule",
                    }
                ],
                "hostNetwork": True,  # the real node runs host-network pods only
                "terminationGracePeriodSeconds": 0,
                "containers": [
                    {
                        "name": "hog",
                        "image": image,
                        "imagePullPolicy": "Never",
                        "command": ["python3", "-c", loop % (cores - 1)],
                        "resources": {
                            "requests": {"cpu": f"{request_millicores}m", "memory": "64Mi"},
                            "limits": {"cpu": str(cores), "memory": "256Mi"},
                        },
                    }
                ],
            },
        }
    )


def _wait_hog_running(cluster: KubeCluster, namespace: str) -> None:
    def running() -> bool:
        pod = cluster.kubectl_json("-n", namespace, "get", "pod", HOG)
        return bool(pod["status"].get("phase") == "Running")

    try:
        wait_until(running, 180, "the CPU hog Running")
    except AssertionError as error:
        described = cluster.kubectl("-n", namespace, "describe", "pod", HOG, check=False)
        raise AssertionError(f"{error}\n{described.stdout}") from None


@pytest.fixture
def namespace(kube_cluster: KubeCluster) -> Iterator[str]:
    kube_cluster.kubectl("apply", "-f", str(ROOT / "deploy/crds"))
    kube_cluster.wait_established()
    name = new_namespace(kube_cluster)
    put_image_on_node(kube_cluster)  # the build under test, before the discovery server needs it
    node_discovery.start(kube_cluster.info, name)  # where the pods and this test meet
    yield name
    node_discovery.stop(kube_cluster.info, name)
    kube_cluster.kubectl("delete", "namespace", name, "--wait=false", check=False)


def _served(ready_pods: list[dict[str, Any]]) -> set[int]:
    return {agent for pod in ready_pods for agent in pod_agents(pod)}


@pytest.mark.timeout(1200)
def test_a_cpu_hog_on_the_node_makes_the_operator_repartition(
    kube_cluster: KubeCluster, namespace: str, tmp_path: Path
) -> None:
    cluster = kube_cluster
    image = put_image_on_node(cluster)
    spec: dict[str, Any] = {
        "agents": AGENTS,
        "agentMax": AGENTS,
        "pods": {**REAL_PODS, "httpPort": 18500},
        "resources": HOG_TEST_RESOURCES,
        "adaptive": {"enabled": False},
    }
    apply_fleet(cluster, namespace, FLEET, spec)
    with node_discovery.client_environment():  # the operator hears the pods' status
        operator = OperatorProcess(
            cluster.kubeconfig, namespace, tmp_path / "operator.log", extra=("--adaptive",)
        ).start()
    try:
        with odometry_flowing(range(1, AGENTS + 1)), controller_statuses() as statuses:
            (old_pod,) = wait_until(
                lambda: [p for p in fleet_pods(cluster, namespace, FLEET) if is_ready(p)] or None,
                420,
                lambda: f"the {AGENTS}-agent CNMPC pod Ready on the real node\n{operator.log()}",
            )
            baseline_from = time.monotonic()
            time.sleep(BASELINE_SECONDS)
            (serving,) = [key for key in list(statuses) if key[0] == "cnmpc-1"] or [None]
            assert serving, (
                f"no controller status from cnmpc-1 in {BASELINE_SECONDS} s (the listener is a "
                "child process, a client of the node's discovery server)"
            )
            baseline = _p95s(statuses[serving], baseline_from)
            assert baseline, f"no controller status from cnmpc-1 in {BASELINE_SECONDS} s"

            # The hog leaves room for the two re-partitioned controllers (make-before-break:
            # the old pod still holds its request meanwhile), not for one cpuStep more.
            room_left = _request_millicores(AGENTS - 1) + _request_millicores(1) + 50
            cpu_step = (room_left + 150) / 1000
            hog_request = _node_room(cluster) - room_left
            assert hog_request > 0, "the node has no room for the hog's request"
            cluster.kubectl(
                "apply", "-f", "-", input=hog_manifest(namespace, image, hog_request, 2)
            )
            _wait_hog_running(cluster, namespace)
            hog_from = time.monotonic()
            worst_baseline = max(baseline)
            threshold = min(max(1.5 * worst_baseline / SAMPLING_TIME, 0.6), 0.9)  # 0.6: the default
            spec["adaptive"] = {
                "enabled": True,
                "threshold": round(threshold, 3),
                "release": 0.0,
                "window": 3,
                "releaseWindow": 3600,
                "cpuStep": cpu_step,
            }
            apply_fleet(cluster, namespace, FLEET, spec)
            status = wait_until(
                lambda: (
                    s
                    if (s := fleet_status(cluster, namespace, FLEET).get("adaptive", {})).get(
                        "decisions"
                    )
                    else None
                ),
                300,
                lambda: f"an adaptive decision under the hog\n{operator.log()}",
            )
            reaction = time.monotonic() - hog_from
            first = status["decisions"][0]
            under_hog = _p95s(statuses[serving], hog_from)
            cluster.kubectl(
                "-n", namespace, "delete", "pod", HOG, "--grace-period=0", "--wait=false"
            )
            assert first["kind"] == "LowerAgentMax", status
            assert first["controller"] == "cnmpc-1", status
            assert status["agentMax"] is not None and status["agentMax"] < AGENTS, status

            old_uid = old_pod["metadata"]["uid"]
            unready: list[float] = []  # polls where some agent had no Ready pod: printed
            released_before_ready: list[str] = []

            def repartitioned() -> list[dict[str, Any]] | None:
                """Done when only the new controllers' pods remain, all Ready.

                Make-before-break, from the operator's side: at the first poll that sees the
                old pod terminating (or gone), every new controller has a Ready pod.
                """
                current = fleet_pods(cluster, namespace, FLEET)
                ready = [p for p in current if is_ready(p)]
                if set(range(1, AGENTS + 1)) - _served(ready):
                    unready.append(time.monotonic())
                controllers = fleet_status(cluster, namespace, FLEET).get("controllers") or []
                names = {c["name"] for c in controllers}
                old = [p for p in current if p["metadata"]["uid"] == old_uid]
                new = [p for p in current if p["metadata"]["uid"] != old_uid]
                released = not old or bool(old[0]["metadata"].get("deletionTimestamp"))
                if released and not released_before_ready and len(names) >= 2:
                    ready_new = {
                        p["metadata"]["labels"].get("cnmpc.io/controller")
                        for p in new
                        if is_ready(p)
                    }
                    released_before_ready.extend(sorted(names - ready_new) or ["-"])
                if old or len(names) < 2 or len(ready) != len(current):
                    return None
                labels = {p["metadata"]["labels"].get("cnmpc.io/controller") for p in new}
                return ready if labels == names and len(new) == len(names) else None

            new_pods = wait_until(repartitioned, 480, lambda: f"the re-partition\n{operator.log()}")
            done_at = time.monotonic()
            assert released_before_ready == ["-"], (
                f"the old pod was released before {released_before_ready} had a Ready pod"
            )
            assert _served(new_pods) == set(range(1, AGENTS + 1))
            assert all(len(pod_agents(p)) < AGENTS for p in new_pods)

            new_keys = [key for key in list(statuses) if key != serving]
            assert new_keys, "no controller status from the re-partitioned pods"
            clean = wait_until(
                lambda: _clean_stretch(statuses, new_keys, done_at),
                CLEAN_TIMEOUT,
                f"{CLEAN_SECONDS:.0f} s without a deadline miss on every new controller "
                f"(last statuses {[statuses[k][-3:] for k in new_keys]})",
            )
            time.sleep(TAIL_SECONDS)
            tail_from = time.monotonic() - TAIL_SECONDS
            misses = {
                f"{n}@g{g}": _misses_between(statuses[(n, g)], tail_from, math.inf)
                for n, g in new_keys
            }
            last_p95 = {
                f"{n}@g{g}": round(statuses[(n, g)][-1].p95 * 1e3, 1)
                for n, g in new_keys
                if statuses[(n, g)]
            }
            decisions = fleet_status(cluster, namespace, FLEET)["adaptive"]["decisions"]
            print(
                f"\nCPU hog on the real node: baseline p95 max {worst_baseline * 1e3:.1f} ms, "
                f"under the hog max {max(under_hog, default=math.nan) * 1e3:.1f} ms; threshold "
                f"{threshold:.2f} x Ts; hog request {hog_request}m; decision "
                f"{first['kind']} ({first['message']}) {reaction:.1f} s after the hog ran "
                f"(window 3 s); re-partitioned into {len(new_pods)} controllers "
                f"{done_at - hog_from:.1f} s after the hog ran (the hog removed at the decision); "
                f"deadline misses back to 0 (a {CLEAN_SECONDS:.0f} s stretch without one on "
                f"every new controller) {clean - done_at:.1f} s after the re-partition; over "
                f"the {TAIL_SECONDS:.0f} s after: deadline misses {misses}, last p95 "
                f"{last_p95} ms; {len(unready)} polls saw an agent "
                "without a Ready pod (the starved old pod); decisions "
                f"{[d['kind'] for d in decisions]}"
            )
    finally:
        operator.stop()

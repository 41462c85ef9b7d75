"""Adaptive scheduling's in-place resize against the real kubelet (the local cluster's node).

A real CNMPC pod on the real node solves for two agents whose odometry the test publishes;
its `/fleet/controller_status` (real solve times) reaches the real operator over DDS. Once the
pod is Ready, busy loops join its container's CPU cgroup, as a CPU-hungry sidecar would, at a
higher priority than the controller: the container's CFS quota is spent by the loops, the
controller gets a small share of what is left and its solve-time p95 rises over the Fleet's
threshold (0.2 x the period). The operator raises the controller's
CPU through the pod's ``resize`` subresource, and the kubelet applies it to the running
container's cgroup in place (same pod, no restart, the CFS quota the new limit). The loop
stops once the raise is decided. The reaction time and the p95s heard are printed, not
asserted.

Without the loop this test relied on the machine being slow: since the cluster's pods get
their CPU weight (local_cluster/cpu_weights), a 2-agent solve's p95 (about 3.4 ms) stayed
under even the lowest threshold (5 ms) and no raise came in 2 of 3 runs (07:02 UTC CI run).

Loops at the controller's own priority were not enough once solves got faster: the kernel's
scheduler (EEVDF) gave the woken controller a fair share, a 2-agent solve finished in the
milliseconds after each quota refill, and a solve's clock starts only when it runs, so the
throttled waits did not count: a CI run heard a p95 of 5.9 ms under three such loops, under
the 20 ms threshold, and no raise came in 180 s. At ten nice levels above it the controller
gets about a tenth of a CPU beside each loop, so a solve takes ten times its CPU time.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from operator_support import (
    OperatorProcess,
    apply_fleet,
    new_namespace,
    wait_for_cpu_raise,
    wait_until,
)
from real_node_support import (
    StatusSample,
    busy_loop_in,
    container_cgroup,
    controller_statuses,
    fleet_pods,
    is_ready,
    odometry_flowing,
    put_image_on_node,
    real_fleet_spec,
)

from local_cluster import node_discovery
from local_cluster.handle import KubeCluster

pytestmark = [pytest.mark.cluster, pytest.mark.dds, pytest.mark.slow]
ROOT = Path(__file__).resolve().parents[2]
FLEET = "adaptive-real"
THRESHOLD = 0.2
"""x samplingTime (20 ms): far over an idle 2-agent p95, far under a throttled one."""
WINDOW_S = 5
"""Seconds over the threshold before a raise, and between raises: the p95 (over the last 300
solves) stays high for about 30 s after the loop stops, and the raises it keeps deciding
meanwhile must fit the node's room, or the operator would lower agentMax instead."""


@pytest.fixture
def namespace(kube_cluster: KubeCluster) -> Iterator[str]:
    kube_cluster.kubectl("apply", "-f", str(ROOT / "deploy/crds"))
    kube_cluster.wait_established()
    name = new_namespace(kube_cluster)
    node_discovery.start(kube_cluster.info, name)  # where the pods and this test meet
    yield name
    node_discovery.stop(kube_cluster.info, name)
    kube_cluster.kubectl("delete", "namespace", name, "--wait=false", check=False)


def _cpu_limit(pod: dict[str, Any]) -> str:
    return str(pod["spec"]["containers"][0]["resources"]["limits"]["cpu"])


def _quota_cores(pod: dict[str, Any], cluster: KubeCluster) -> float:
    cpu = container_cgroup("cpu", pod, cluster)
    quota = int((cpu / "cpu.cfs_quota_us").read_text())
    return quota / int((cpu / "cpu.cfs_period_us").read_text())


def _millicores(quantity: str) -> int:
    return int(quantity[:-1]) if quantity.endswith("m") else int(float(quantity) * 1000)


def _heard(statuses: dict[tuple[str, int], list[StatusSample]]) -> str:
    """The last p95s [ms] of every controller heard, for the failure message and the print."""
    return (
        ", ".join(
            f"{name}/{generation}: " + " ".join(f"{s.p95 * 1e3:.1f}" for s in samples[-12:])
            for (name, generation), samples in sorted(statuses.items())
        )
        or "none"
    )


@pytest.mark.timeout(900)
def test_an_overloaded_real_pod_is_resized_in_place_by_the_operator(
    kube_cluster: KubeCluster, namespace: str, tmp_path: Path
) -> None:
    cluster = kube_cluster
    put_image_on_node(cluster)
    spec = real_fleet_spec(2, http_port=18400)
    spec["adaptive"] = {
        "enabled": True,
        "threshold": THRESHOLD,
        "release": 0.0,
        "window": WINDOW_S,
        "releaseWindow": 3600,
        "cpuStep": 0.1,
    }
    apply_fleet(cluster, namespace, FLEET, spec)
    with node_discovery.client_environment():  # the operator hears the pods' status
        operator = OperatorProcess(
            cluster.kubeconfig, namespace, tmp_path / "operator.log", extra=("--adaptive",)
        ).start()
    try:
        with odometry_flowing(range(1, 3)), controller_statuses() as statuses:
            (pod,) = wait_until(
                lambda: [p for p in fleet_pods(cluster, namespace, FLEET) if is_ready(p)] or None,
                420,
                lambda: f"the CNMPC pod Ready on the real node\n{operator.log()}",
            )
            ready_at = time.monotonic()
            before = _cpu_limit(pod)
            with busy_loop_in(container_cgroup("cpu", pod, cluster)):
                status = wait_for_cpu_raise(
                    cluster,
                    namespace,
                    FLEET,
                    180,
                    lambda: f"a CPU raise; p95s heard {_heard(statuses)}\n{operator.log()}",
                )
            raised_at = time.monotonic()
            assert status["adaptive"]["mode"] == "resize", status["adaptive"]
            uid = pod["metadata"]["uid"]

            def applied_in_place() -> dict[str, Any] | None:
                """The same pod, its limit raised, and its container's quota at that limit."""
                (now,) = [
                    p for p in fleet_pods(cluster, namespace, FLEET) if p["metadata"]["uid"] == uid
                ]
                limit = _millicores(_cpu_limit(now)) / 1000
                if _cpu_limit(now) == before or abs(_quota_cores(now, cluster) - limit) > 1e-3:
                    return None
                return now

            resized = wait_until(
                applied_in_place, 180, lambda: f"the raise in place\n{operator.log()}"
            )
            print(
                f"adaptive on the real node: {before} -> {_cpu_limit(resized)} in place; raise "
                f"decided {raised_at - ready_at:.1f} s after the loop started (window "
                f"{WINDOW_S} s), quota applied {time.monotonic() - raised_at:.1f} s later; "
                f"p95s heard {_heard(statuses)}"
            )
            assert resized["status"]["containerStatuses"][0]["restartCount"] == 0
            assert len(fleet_pods(cluster, namespace, FLEET)) == 1, (
                "no rollout: the same pod, resized"
            )
    finally:
        operator.stop()

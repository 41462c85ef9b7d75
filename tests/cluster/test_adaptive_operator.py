"""Adaptive scheduling against the real control plane, the real operator and real DDS.

A test node publishes `/fleet/controller_status` as the CNMPC pods would (they run on kwok's
fake nodes here, so their solve times are the test's to choose): a p95 over the threshold
for the window makes the operator raise that controller's CPU (in place where the apiserver
takes a pod resize, else through the template) or, with no room on any node, lower the
effective agentMax; each decision shows in status.adaptive, the Adapted condition and an
Event. The numbers printed are the reaction times (the asserts allow a busy machine).
"""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

import pytest
from operator_support import (
    OperatorProcess,
    apply_fleet,
    condition,
    deployments,
    fleet_status,
    wait_for_cpu_raise,
    wait_until,
)

from cnmpc_fleet.ros.fleet_msgs import ControllerStatus
from cnmpc_fleet.ros.transport import open_transport
from local_cluster.handle import KubeCluster

pytestmark = [pytest.mark.cluster, pytest.mark.dds, pytest.mark.slow]
ROOT = Path(__file__).resolve().parents[2]
FLEET = "adaptive"
OVERLOADED_P95 = 0.09
"""s: over 0.6 x samplingTime (0.1 s), the default threshold"""


class StatusPublisher:
    """Publishes one ControllerStatus per controller of the Fleet's status, twice a second."""

    def __init__(self, cluster: KubeCluster, namespace: str, p95: dict[str, float]) -> None:
        self.cluster, self.namespace, self.p95 = cluster, namespace, p95
        self.stopped = threading.Event()
        self.transport = open_transport("test_controller_status")
        self.publisher = self.transport.publisher("/fleet/controller_status", ControllerStatus)
        self.thread = threading.Thread(target=self._loop, daemon=True)

    def __enter__(self) -> StatusPublisher:
        self.thread.start()
        return self

    def __exit__(self, *_: object) -> None:
        self.stopped.set()
        self.thread.join(timeout=10)
        self.transport.close()

    def _loop(self) -> None:
        while not self.stopped.wait(0.5):
            try:
                status = fleet_status(self.cluster, self.namespace, FLEET)
            except Exception:
                continue
            for entry in status.get("controllers", []):
                self.publisher.publish(
                    ControllerStatus(
                        controller_id=entry["name"],
                        generation=int(entry["generation"]),
                        agents=list(entry["agents"]),
                        ready=True,
                        solve_time_median=self.p95.get(entry["name"], 0.005) / 2,
                        solve_time_p95=self.p95.get(entry["name"], 0.005),
                        solves=100,
                    )
                )


def events(cluster: KubeCluster, namespace: str) -> list[dict[str, Any]]:
    items: list[dict[str, Any]] = cluster.kubectl_json("-n", namespace, "get", "events")["items"]
    return [e for e in items if e.get("involvedObject", {}).get("kind") == "Fleet"]


def cpu_limit(deployment: dict[str, Any]) -> str:
    container = deployment["spec"]["template"]["spec"]["containers"][0]
    return str(container["resources"]["limits"]["cpu"])


def start_operator(cluster: KubeCluster, namespace: str, tmp_path: Path) -> OperatorProcess:
    return OperatorProcess(
        cluster.kubeconfig, namespace, tmp_path / "operator.log", extra=("--adaptive",)
    ).start()


def test_an_overloaded_controller_gets_more_cpu_reported_in_status_condition_and_event(
    kube_cluster: KubeCluster, namespace: str, tmp_path: Path
) -> None:
    cluster = kube_cluster
    spec = {"agents": 4, "adaptive": {"enabled": True, "window": 2, "releaseWindow": 600}}
    apply_fleet(cluster, namespace, FLEET, spec)
    operator = start_operator(cluster, namespace, tmp_path)
    try:
        wait_until(lambda: fleet_status(cluster, namespace, FLEET).get("controllers"), 60, "plan")
        before = cpu_limit(deployments(cluster, namespace)[0])
        started = time.monotonic()
        with StatusPublisher(cluster, namespace, {"cnmpc-1": OVERLOADED_P95}):
            status = wait_for_cpu_raise(
                cluster, namespace, FLEET, 60, lambda: f"a CPU raise\n{operator.log()}"
            )
            reaction = time.monotonic() - started
        print(f"adaptive reaction: CPU raised {reaction:.1f} s after the overload began")
        assert status["adaptive"]["cpuBoostMillicores"]["cnmpc-1"] >= 500
        adapted = wait_until(
            lambda: condition(fleet_status(cluster, namespace, FLEET), "Adapted"), 30, "Adapted"
        )
        assert adapted["status"] == "True" and adapted["reason"] == "RaiseCpu"
        wait_until(
            lambda: any(e["reason"] == "RaiseCpu" for e in events(cluster, namespace)),
            30,
            "a RaiseCpu event",
        )
        mode = fleet_status(cluster, namespace, FLEET)["adaptive"]["mode"]
        print(f"adaptive: the raise reached the pods by {mode}")
        if mode == "rollout":
            wait_until(
                lambda: cpu_limit(deployments(cluster, namespace)[0]) != before,
                30,
                "the raise in the Deployment's template",
            )
        else:
            assert cpu_limit(deployments(cluster, namespace)[0]) == before, "no rollout"
            pods = cluster.kubectl_json("-n", namespace, "get", "pods")["items"]
            assert any(
                p["spec"]["containers"][0]["resources"]["limits"]["cpu"] != before for p in pods
            ), "the pod resized in place"
    finally:
        operator.stop()


def test_with_no_room_on_any_node_agent_max_is_lowered_and_the_fleet_re_partitioned(
    kube_cluster: KubeCluster, namespace: str, tmp_path: Path
) -> None:
    cluster = kube_cluster
    spec = {
        "agents": 10,
        "agentMax": 7,
        "adaptive": {"enabled": True, "window": 2, "releaseWindow": 600, "cpuStep": 64},
        "resources": {"cpuCap": 64},
    }
    apply_fleet(cluster, namespace, FLEET, spec)
    operator = start_operator(cluster, namespace, tmp_path)
    try:
        wait_until(lambda: len(deployments(cluster, namespace)) == 2, 60, "two controllers")
        with StatusPublisher(cluster, namespace, {"cnmpc-1": OVERLOADED_P95}):
            wait_until(
                lambda: fleet_status(cluster, namespace, FLEET).get("adaptive", {}).get("agentMax"),
                60,
                lambda: f"agentMax lowered\n{operator.log()}",
            )
        status = fleet_status(cluster, namespace, FLEET)
        assert status["adaptive"]["agentMax"] == 4
        assert status["adaptive"]["decisions"][-1]["kind"] == "LowerAgentMax"
        wait_until(lambda: len(deployments(cluster, namespace)) == 3, 60, "three controllers")
        assert condition(fleet_status(cluster, namespace, FLEET), "Adapted")["reason"] == (
            "LowerAgentMax"
        )
    finally:
        operator.stop()

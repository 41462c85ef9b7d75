"""The operator against the real local control plane: scaling, drift, restarts, bad specs."""

from __future__ import annotations

import json
import socket
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from operator_support import (
    OperatorProcess,
    agents_of,
    apply_fleet,
    condition,
    deployments,
    fleet_manifest,
    fleet_plan,
    fleet_status,
    new_namespace,
    wait_until,
)

from fleet_operator.capacity import parse_quantity
from local_cluster.handle import KubeCluster

pytestmark = [pytest.mark.cluster, pytest.mark.slow]
ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def cluster(kube_cluster: KubeCluster) -> KubeCluster:
    kube_cluster.kubectl("apply", "-f", str(ROOT / "deploy/crds"))
    kube_cluster.wait_established()
    return kube_cluster


@pytest.fixture
def namespace(cluster: KubeCluster) -> Iterator[str]:
    name = new_namespace(cluster)
    yield name
    cluster.kubectl("delete", "namespace", name, "--wait=false", check=False)


@pytest.fixture
def operator(cluster: KubeCluster, namespace: str, tmp_path: Path) -> Iterator[OperatorProcess]:
    process = OperatorProcess(cluster.kubeconfig, namespace, tmp_path / "operator.log").start()
    yield process
    process.stop()
    print(process.log())


def live_assignment(cluster: KubeCluster, namespace: str) -> dict[str, list[int]]:
    return {
        d["metadata"]["labels"]["cnmpc.io/controller"]: agents_of(d)
        for d in deployments(cluster, namespace)
        if d["metadata"].get("deletionTimestamp") is None
    }


def requests_of(deployment: dict[str, Any]) -> dict[str, Any]:
    resources = deployment["spec"]["template"]["spec"]["containers"][0]["resources"]
    return {
        kind: {k: parse_quantity(v) for k, v in values.items()}
        for kind, values in resources.items()
    }


def plan_resources(controller: dict[str, Any]) -> dict[str, Any]:
    return {
        kind: {k: parse_quantity(v) for k, v in values.items()}
        for kind, values in controller["resources"].items()
    }


def converged(cluster: KubeCluster, namespace: str, plan: dict[str, Any]) -> bool:
    expected = {c["name"]: c["agents"] for c in plan["controllers"]}
    if live_assignment(cluster, namespace) != expected:
        return False
    status = fleet_status(cluster, namespace, "fleet")
    return (
        len(cluster.kubectl_json("-n", namespace, "get", "services")["items"]) == len(expected)
        and condition(status, "Ready").get("status") == "True"
    )


def test_scaling_follows_fleet_plan(
    cluster: KubeCluster, namespace: str, operator: OperatorProcess, tmp_path: Path
) -> None:
    previous: Path | None = None
    for agents in (4, 7, 10, 21, 0):
        args = ["--agents", str(agents), "--agent-max", "7"]
        if previous is not None:
            args += ["--from", str(previous)]
        plan = fleet_plan(*args)
        previous = tmp_path / f"plan-{agents}.json"
        previous.write_text(json.dumps(plan))
        apply_fleet(cluster, namespace, "fleet", {"agents": agents, "agentMax": 7})
        wait_until(
            lambda plan=plan: converged(cluster, namespace, plan),
            90,
            lambda agents=agents: f"{agents} agents to converge\n{operator.log()}",
        )
        live = {
            d["metadata"]["labels"]["cnmpc.io/controller"]: d
            for d in deployments(cluster, namespace)
        }
        for controller in plan["controllers"]:
            assert requests_of(live[controller["name"]]) == plan_resources(controller)
        status = fleet_status(cluster, namespace, "fleet")
        assert status["controllerCount"] == len(plan["controllers"])
        moved = [m for m in plan["migrations"] if m["from"] is not None]
        if agents == 10:
            assert moved == [
                {"agent": 6, "from": "cnmpc-1", "to": "cnmpc-2"},
                {"agent": 7, "from": "cnmpc-1", "to": "cnmpc-2"},
            ]
            assert [m for m in status["migrations"] if m["from"]] == moved


def test_owned_objects_carry_labels_owner_probes_and_args(
    cluster: KubeCluster, namespace: str, operator: OperatorProcess
) -> None:
    apply_fleet(cluster, namespace, "fleet", {"agents": 3, "nmpc": {"horizon": 25}})
    wait_until(lambda: live_assignment(cluster, namespace), 60, "a deployment")
    deployment = deployments(cluster, namespace)[0]
    fleet_uid = cluster.kubectl_json("-n", namespace, "get", "fleet", "fleet")["metadata"]["uid"]
    owner = deployment["metadata"]["ownerReferences"][0]
    assert owner["uid"] == fleet_uid and owner["controller"] is True
    labels = deployment["metadata"]["labels"]
    assert labels["app.kubernetes.io/part-of"] == "cnmpc-fleet"
    assert labels["app.kubernetes.io/managed-by"] == "cnmpc-fleet-operator"
    container = deployment["spec"]["template"]["spec"]["containers"][0]
    args = container["args"]
    assert args[:9] == [
        "cnmpc",
        "--controller",
        "cnmpc-1",
        "--agent-ids",
        "1,2,3",
        "--generation",
        "1",
        "--http",
        "$(POD_IP):18002",  # the address the kubelet probes; cnmpc-1's first host port
    ]
    assert args[args.index("--nmpc-horizon") + 1] == "25"
    assert container["readinessProbe"]["httpGet"]["path"] == "/readyz"
    assert container["livenessProbe"]["httpGet"]["path"] == "/healthz"
    service = cluster.kubectl_json("-n", namespace, "get", "service", "fleet-cnmpc-1")
    assert service["spec"]["ports"][0]["port"] == 18002
    assert service["metadata"]["ownerReferences"][0]["uid"] == fleet_uid


def test_drift_is_repaired_within_seconds(
    cluster: KubeCluster, namespace: str, operator: OperatorProcess
) -> None:
    apply_fleet(cluster, namespace, "fleet", {"agents": 10})
    plan = fleet_plan("--agents", "10")
    wait_until(lambda: converged(cluster, namespace, plan), 60, "convergence")
    cluster.kubectl("-n", namespace, "delete", "deployment", "fleet-cnmpc-2", "--wait=true")
    wait_until(lambda: "cnmpc-2" in live_assignment(cluster, namespace), 15, "restored deploy")
    cluster.kubectl("-n", namespace, "delete", "service", "fleet-cnmpc-1")
    wait_until(
        lambda: (
            cluster.kubectl(
                "-n", namespace, "get", "service", "fleet-cnmpc-1", check=False
            ).returncode
            == 0
        ),
        15,
        "restored service",
    )
    patch = {
        "spec": {
            "template": {
                "spec": {"containers": [{"name": "cnmpc", "resources": {"requests": {"cpu": "1"}}}]}
            }
        }
    }
    cluster.kubectl(
        "-n",
        namespace,
        "patch",
        "deployment",
        "fleet-cnmpc-1",
        "--type=strategic",
        "-p",
        json.dumps(patch),
    )

    def request_restored() -> bool:
        live = {d["metadata"]["name"]: d for d in deployments(cluster, namespace)}
        return requests_of(live["fleet-cnmpc-1"]) == plan_resources(plan["controllers"][0])

    wait_until(request_restored, 15, "restored requests")


def test_restart_changes_nothing(
    cluster: KubeCluster, namespace: str, operator: OperatorProcess, tmp_path: Path
) -> None:
    apply_fleet(cluster, namespace, "fleet", {"agents": 15})
    plan = fleet_plan("--agents", "15")
    wait_until(lambda: converged(cluster, namespace, plan), 60, "convergence")

    def versions() -> dict[str, str]:
        objects = cluster.kubectl_json("-n", namespace, "get", "deployments,services")["items"]
        return {
            f"{o['kind']}/{o['metadata']['name']}": o["metadata"]["resourceVersion"]
            for o in objects
        }

    before = versions()
    operator.stop()
    again = OperatorProcess(cluster.kubeconfig, namespace, tmp_path / "again.log").start()
    try:
        wait_until(lambda: "resume handled" in again.log(), 60, "resume handler")
        time.sleep(3)  # three scheduler ticks: none may change anything
        assert versions() == before
    finally:
        again.stop()


def test_killed_mid_scale_converges_without_duplicates(
    cluster: KubeCluster, namespace: str, operator: OperatorProcess, tmp_path: Path
) -> None:
    apply_fleet(cluster, namespace, "fleet", {"agents": 7})
    wait_until(lambda: converged(cluster, namespace, fleet_plan("--agents", "7")), 60, "7")
    apply_fleet(cluster, namespace, "fleet", {"agents": 70})
    wait_until(lambda: len(live_assignment(cluster, namespace)) >= 2, 30, "scale started")
    operator.kill()
    again = OperatorProcess(cluster.kubeconfig, namespace, tmp_path / "again.log").start()
    try:
        seven = tmp_path / "seven.json"
        seven.write_text(json.dumps(fleet_plan("--agents", "7")))
        plan = fleet_plan("--agents", "70", "--from", str(seven))
        wait_until(
            lambda: converged(cluster, namespace, plan),
            120,
            lambda: f"convergence after restart\n{again.log()}",
        )
        names = [d["metadata"]["name"] for d in deployments(cluster, namespace)]
        assert len(names) == len(set(names)) == 10

        def one_pod_each() -> bool:
            pods = cluster.kubectl_json("-n", namespace, "get", "pods")["items"]
            owners = [
                p["metadata"]["labels"]["cnmpc.io/controller"]
                for p in pods
                if p["metadata"].get("deletionTimestamp") is None
            ]
            return sorted(owners) == sorted(set(owners)) and len(owners) == 10

        wait_until(one_pod_each, 60, "exactly one pod per controller")
    finally:
        again.stop()


def test_deleting_the_fleet_removes_everything_it_owned(
    cluster: KubeCluster, namespace: str, operator: OperatorProcess
) -> None:
    apply_fleet(cluster, namespace, "fleet", {"agents": 14})
    wait_until(lambda: converged(cluster, namespace, fleet_plan("--agents", "14")), 60, "up")
    operator.stop()
    cluster.kubectl("-n", namespace, "delete", "fleet", "fleet", "--wait=true", timeout=30)

    def all_gone() -> bool:
        objects = cluster.kubectl_json("-n", namespace, "get", "deployments,services,pods")
        return not objects["items"]

    wait_until(all_gone, 60, "garbage collection of owned objects")


@pytest.mark.parametrize(
    ("spec", "field_name"),
    [
        ({"agents": 3, "agentMax": 0}, "spec.agentMax"),
        ({"agents": -1}, "spec.agents"),
        ({"agents": 3, "resources": {"horizonFactor": 1.0}}, "spec.resources.horizonFactor"),
        ({"agents": 3, "nmpc": {"solver": "magic"}}, "spec.nmpc.solver"),
        ({"agents": 3, "resources": {"cpuMin": 2.0, "cpuMax": 1.0}}, "cpuMin must not exceed"),
        ({"agentMax": 3}, "spec.agents"),
    ],
)
def test_invalid_fleets_are_rejected_by_the_apiserver(
    cluster: KubeCluster, namespace: str, spec: dict[str, Any], field_name: str
) -> None:
    result = cluster.kubectl(
        "apply", "-f", "-", input=fleet_manifest("bad", namespace, spec), check=False
    )
    assert result.returncode != 0
    assert field_name in result.stderr, result.stderr


def test_big_controllers_avoid_the_small_node_and_unschedulable_ones_degrade(
    cluster: KubeCluster, namespace: str, operator: OperatorProcess
) -> None:
    apply_fleet(
        cluster,
        namespace,
        "fleet",
        {
            "agents": 6,
            "agentMax": 2,
            "resources": {"cpuPerAgent": 0, "cpuMin": 5, "cpuMax": 5, "cpuCap": 64},
        },
    )
    wait_until(lambda: len(live_assignment(cluster, namespace)) == 3, 60, "3 controllers")

    def placed() -> list[str] | None:
        pods = cluster.kubectl_json("-n", namespace, "get", "pods")["items"]
        nodes = [p["spec"].get("nodeName") for p in pods]
        return nodes if len(nodes) == 3 and all(nodes) else None

    assert "worker-3" not in wait_until(placed, 60, "pods scheduled")
    apply_fleet(
        cluster,
        namespace,
        "fleet",
        {
            "agents": 6,
            "agentMax": 2,
            "resources": {"cpuPerAgent": 0, "cpuMin": 20, "cpuMax": 20, "cpuCap": 64},
        },
    )

    def degraded() -> dict[str, Any] | None:
        state = condition(fleet_status(cluster, namespace, "fleet"), "Degraded")
        return state if state.get("reason") == "Unschedulable" else None

    state = wait_until(degraded, 90, "Degraded=Unschedulable")
    assert state["status"] == "True" and "cannot be scheduled" in state["message"]
    assert condition(fleet_status(cluster, namespace, "fleet"), "Ready")["status"] == "False"


def test_requests_larger_than_any_node_leave_running_controllers_alone(
    cluster: KubeCluster, namespace: str, operator: OperatorProcess
) -> None:
    apply_fleet(cluster, namespace, "fleet", {"agents": 4})
    wait_until(lambda: converged(cluster, namespace, fleet_plan("--agents", "4")), 60, "up")
    before = deployments(cluster, namespace)[0]["metadata"]["resourceVersion"]
    apply_fleet(
        cluster,
        namespace,
        "fleet",
        {"agents": 4, "resources": {"cpuMin": 40, "cpuMax": 40, "cpuCap": 64}},
    )

    def degraded() -> dict[str, Any] | None:
        state = condition(fleet_status(cluster, namespace, "fleet"), "Degraded")
        return state if state.get("reason") == "RequestsExceedNodeCapacity" else None

    state = wait_until(degraded, 60, "Degraded=RequestsExceedNodeCapacity")
    assert "fit on no node" in state["message"]
    assert deployments(cluster, namespace)[0]["metadata"]["resourceVersion"] == before
    printed = cluster.kubectl("-n", namespace, "get", "fleets").stdout
    assert "fleet" in printed and "True" in printed


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def test_kubectl_scale_sets_spec_agents_and_events_and_metrics_tell_the_story(
    cluster: KubeCluster, namespace: str, tmp_path: Path
) -> None:
    port = free_port()
    operator = OperatorProcess(
        cluster.kubeconfig,
        namespace,
        tmp_path / "operator.log",
        extra=("--metrics", f"127.0.0.1:{port}"),
    ).start()
    try:
        apply_fleet(cluster, namespace, "fleet", {"agents": 7, "agentMax": 7})
        wait_until(
            lambda: fleet_status(cluster, namespace, "fleet").get("agents") == 7,
            90,
            lambda: f"7 agents planned\n{operator.log()}",
        )
        cluster.kubectl("-n", namespace, "scale", "fleet", "fleet", "--replicas", "10")
        fleet = cluster.kubectl_json("-n", namespace, "get", "fleet", "fleet")
        assert fleet["spec"]["agents"] == 10  # the scale subresource writes spec.agents
        wait_until(
            lambda: fleet_status(cluster, namespace, "fleet").get("agents") == 10,
            90,
            lambda: f"10 agents planned\n{operator.log()}",
        )
        scale = json.loads(
            cluster.kubectl(
                "get", "--raw", f"/apis/cnmpc.io/v1alpha1/namespaces/{namespace}/fleets/fleet/scale"
            ).stdout
        )
        assert scale["spec"]["replicas"] == 10 and scale["status"]["replicas"] == 10

        def normal_events() -> dict[str, list[str]] | None:
            items = cluster.kubectl_json(
                "-n",
                namespace,
                "get",
                "events",
                "--field-selector",
                "involvedObject.kind=Fleet,involvedObject.name=fleet,type=Normal",
            )["items"]
            found: dict[str, list[str]] = {}
            for item in items:
                found.setdefault(item["reason"], []).append(item["message"])
            return found if "Migrating" in found else None

        events = wait_until(normal_events, 30, "a Migrating event")
        assert any(m.startswith("agents 6,7 cnmpc-1 -> cnmpc-2") for m in events["Migrating"])
        assert any("7 -> 10 agents on 1 -> 2 controllers" in m for m in events["Scaled"])
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/metrics", timeout=10) as response:
            metrics = response.read().decode()
        assert "fleet_operator_reconcile_seconds_count" in metrics
        count = next(
            float(line.split()[-1])
            for line in metrics.splitlines()
            if line.startswith("fleet_operator_reconcile_seconds_count")
        )
        assert count >= 2
    finally:
        operator.stop()
        print(operator.log())

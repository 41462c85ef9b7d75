"""`helm install` of charts/cnmpc-fleet on the local cluster (helm built with it): on the kwok
nodes with the default values, and for real on the real node with its values file."""

from __future__ import annotations

import base64
import subprocess
from pathlib import Path
from typing import Any

import pytest
import yaml
from operator_support import condition, fleet_status, wait_until
from real_node_support import is_ready, odometry_flowing, put_image_on_node

from local_cluster import node as real_node
from local_cluster import node_discovery
from local_cluster.handle import KubeCluster
from udp_proxy.wire import check_key

pytestmark = pytest.mark.cluster
ROOT = Path(__file__).resolve().parents[2]
CHART = str(ROOT / "charts/cnmpc-fleet")
NAMESPACE = "helm-test"


def test_helm_lint_passes(kube_cluster: KubeCluster) -> None:
    result = kube_cluster.helm("lint", CHART)
    assert "0 chart(s) failed" in result.stdout


def test_a_bad_value_fails_the_install_naming_it(kube_cluster: KubeCluster) -> None:
    result = kube_cluster.helm(
        "template", "t", CHART, "--set", "fleet.spec.resources.horizonFactor=1", check=False
    )
    assert result.returncode != 0
    assert "/fleet/spec/resources/horizonFactor" in result.stderr


def _link_key(cluster: KubeCluster) -> bytes:
    secret = cluster.kubectl_json("-n", NAMESPACE, "get", "secret", "fleet-a-link-key")
    return base64.b64decode(secret["data"]["link.key"])


def _pod_nodes(cluster: KubeCluster) -> dict[str, str] | None:
    pods: list[dict[str, Any]] = cluster.kubectl_json("-n", NAMESPACE, "get", "pods")["items"]
    nodes = {
        p["metadata"]["labels"]["app.kubernetes.io/name"]: p["spec"].get("nodeName", "")
        for p in pods
    }
    return nodes if len(nodes) == 4 and all(nodes.values()) else None


def test_install_upgrade_uninstall_on_the_control_plane(kube_cluster: KubeCluster) -> None:
    cluster = kube_cluster
    install = ("fleet-a", CHART, "-n", NAMESPACE, "--create-namespace")
    cluster.helm("install", *install, "--set", "fleet.create=true", "--set", "fleet.spec.agents=4")
    try:
        nodes = wait_until(lambda: _pod_nodes(cluster), 60, "system pods scheduled")
        assert set(nodes) == {
            "cnmpc-fleet-operator",
            "cnmpc-fleet-proxy",
            "cnmpc-fleet-planner",
            "cnmpc-fleet-discovery",
        }
        # No node selector by default: nothing stays Pending, and only pods asking for it
        # land on the (tainted) real node.
        assert set(nodes.values()) <= {"worker-1", "worker-2", "worker-3"}
        planner = f"system:serviceaccount:{NAMESPACE}:fleet-a-planner"
        allowed = cluster.kubectl(
            "auth", "can-i", "patch", "fleets.cnmpc.io/demo", "-n", NAMESPACE, f"--as={planner}",
            check=False,
        )  # fmt: skip
        assert allowed.stdout.strip() == "yes"
        fleet = cluster.kubectl_json("-n", NAMESPACE, "get", "fleet", "demo")
        assert fleet["spec"]["agents"] == 4 and fleet["spec"]["agentMax"] == 7
        assert fleet["spec"]["nmpc"]["solver"] == "sqp-corridor", "model defaults applied"
        key = _link_key(cluster)
        assert check_key(bytes.fromhex(key.decode()), "chart") and len(key) == 64, "F7: it passes"
        service = cluster.kubectl_json("-n", NAMESPACE, "get", "service", "fleet-a-proxy")
        agents = next(p for p in service["spec"]["ports"] if p["name"] == "agents")
        assert (agents["protocol"], agents["nodePort"]) == ("UDP", 30900)

        # The planner scales the fleet (its own field manager, as `fleet planner` patches);
        # an upgrade then applies the chart server-side without a conflict on spec.agents and
        # keeps the planner's count, while the chart's other changes land.
        cluster.kubectl(
            "-n", NAMESPACE, "patch", "fleet", "demo", "--type", "merge",
            "-p", '{"spec": {"agents": 9}}', "--field-manager", "cnmpc-fleet-planner",
        )  # fmt: skip
        upgrade = cluster.helm(
            "upgrade", *install[:2], "-n", NAMESPACE, "--reuse-values",
            "--set", "fleet.spec.nmpc.samplingTime=0.2", "--set", "fleet.spec.agents=4",
            check=False,
        )  # fmt: skip
        assert upgrade.returncode == 0, upgrade.stderr
        spec = cluster.kubectl_json("-n", NAMESPACE, "get", "fleet", "demo")["spec"]
        assert spec["agents"] == 9, "the live count wins over the chart's initial one"
        assert spec["nmpc"]["samplingTime"] == 0.2, "a decimal --set reaches the Fleet"
        assert _link_key(cluster) == key, "the robots' key survives an upgrade"
    finally:
        cluster.helm("uninstall", "fleet-a", "-n", NAMESPACE, "--wait", check=False)
    remaining = cluster.kubectl_json("-n", NAMESPACE, "get", "deployments,services,secrets")
    assert [item["metadata"]["name"] for item in remaining["items"]] == []
    cluster.kubectl("delete", "namespace", NAMESPACE, "--wait=false", check=False)


REAL_NAMESPACE = "helm-real"
REAL_VALUES = str(ROOT / "deploy/local-cluster/values-local.yaml")
SYSTEM_PODS = (
    "cnmpc-fleet-operator",
    "cnmpc-fleet-proxy",
    "cnmpc-fleet-planner",
    "cnmpc-fleet-discovery",
)


def _running_on_the_real_node(cluster: KubeCluster) -> dict[str, dict[str, Any]] | None:
    pods = cluster.kubectl_json("-n", REAL_NAMESPACE, "get", "pods")["items"]
    named = {p["metadata"]["labels"].get("app.kubernetes.io/name"): p for p in pods}
    wanted = (*SYSTEM_PODS, "cnmpc")
    if not all(named.get(n, {}).get("status", {}).get("phase") == "Running" for n in wanted):
        return None
    return named


@pytest.mark.slow
def test_helm_on_the_real_node_runs_every_pod_and_its_test_passes(
    kube_cluster: KubeCluster,
) -> None:
    """Every pod of the release runs from the image; `helm test` passes; uninstall cleans up."""
    cluster = kube_cluster
    put_image_on_node(cluster)
    release = ("fleet-r", CHART, "-n", REAL_NAMESPACE)
    cluster.helm(
        "install", *release, "--create-namespace", "-f", REAL_VALUES,
        "--set", "fleet.create=true", "--set", f"operator.watchNamespaces={{{REAL_NAMESPACE}}}",
    )  # fmt: skip
    try:
        pods = wait_until(lambda: _running_on_the_real_node(cluster), 240, "every pod Running")
        assert {p["spec"]["nodeName"] for p in pods.values()} == {real_node.NODE_NAME}
        for name in SYSTEM_PODS:
            pod = pods[name]
            assert pod["spec"]["hostNetwork"] is True
            assert pod["status"]["podIP"] == real_node.NODE_IP
            if name != "cnmpc-fleet-discovery":  # every ROS pod, the operator's loop too
                env = {e["name"]: e.get("value") for e in pod["spec"]["containers"][0]["env"]}
                assert env["ROS_DISCOVERY_SERVER"] == node_discovery.DISCOVERY_SERVER, name
        fleet = cluster.kubectl_json("-n", REAL_NAMESPACE, "get", "fleet", "demo")
        assert fleet["spec"]["pods"]["discovery"] == node_discovery.DISCOVERY_SERVER
        with odometry_flowing(range(1, 5)):
            status = wait_until(
                lambda: (
                    (s := fleet_status(cluster, REAL_NAMESPACE, "demo"))
                    and condition(s, "Ready").get("status") == "True"
                    and s
                ),
                240,
                "the chart's Fleet Ready (operator pod, CNMPC pod through its probes)",
            )
            assert status["readyControllers"] == status["controllerCount"] == 1
        wait_until(
            lambda: (
                (found := _running_on_the_real_node(cluster))
                and all(is_ready(found[name]) for name in SYSTEM_PODS)
            ),
            120,
            "the operator, proxy and planner pods Ready",
        )
        tested = cluster.helm(
            "test", "fleet-r", "-n", REAL_NAMESPACE, "--timeout", "180s", timeout=240
        )
        assert "Phase:          Succeeded" in tested.stdout or "Succeeded" in tested.stdout
    finally:
        cluster.helm(
            "uninstall",
            "fleet-r",
            "-n",
            REAL_NAMESPACE,
            "--wait",
            "--timeout",
            "120s",
            check=False,
            timeout=180,
        )
    wait_until(
        lambda: not cluster.kubectl_json("-n", REAL_NAMESPACE, "get", "pods")["items"],
        120,
        "every pod of the release gone",
    )
    kinds = "deployments,services,secrets,serviceaccounts,roles,rolebindings,pods"
    left = cluster.kubectl_json("-n", REAL_NAMESPACE, "get", kinds)["items"]
    assert [f"{i['kind']}/{i['metadata']['name']}" for i in left] == ["ServiceAccount/default"]
    cluster_wide = cluster.kubectl_json(
        "get", "clusterroles,clusterrolebindings", "-l", "app.kubernetes.io/instance=fleet-r"
    )["items"]
    assert cluster_wide == []
    cluster.kubectl("delete", "namespace", REAL_NAMESPACE, "--wait=false", check=False)


def test_the_kind_and_k3d_quickstarts_render_and_map_the_proxy_port(
    kube_cluster: KubeCluster,
) -> None:
    """The quickstart values render; both cluster configs map the proxy's UDP NodePort.

    (kind.yaml is checked against kind's Go types by deploy/quickstart/check; neither tool
    can run here without Docker.)
    """
    quickstart = ROOT / "deploy/quickstart"
    rendered = [
        d
        for d in yaml.safe_load_all(
            kube_cluster.helm(
                "template", "demo", CHART, "-f", str(quickstart / "values-quickstart.yaml")
            ).stdout
        )
        if d
    ]
    (service,) = [
        d for d in rendered if d["kind"] == "Service" and "proxy" in d["metadata"]["name"]
    ]
    node_port = next(p["nodePort"] for p in service["spec"]["ports"] if p["protocol"] == "UDP")
    (fleet,) = [d for d in rendered if d["kind"] == "Fleet"]
    assert fleet["spec"]["agents"] == 10
    for deployment in (d for d in rendered if d["kind"] == "Deployment"):
        pod = deployment["spec"]["template"]["spec"]
        assert pod["hostNetwork"] is True and "nodeSelector" not in pod
        assert pod["containers"][0]["imagePullPolicy"] == "Never"
    kind = yaml.safe_load((quickstart / "kind.yaml").read_text())
    checked = _kind_check(quickstart / "kind.yaml")
    assert checked.returncode == 0, checked.stderr
    assert "valid kind kind.x-k8s.io/v1alpha4 Cluster" in checked.stdout
    mapping = kind["nodes"][0]["extraPortMappings"][0]
    assert (mapping["containerPort"], mapping["protocol"]) == (node_port, "UDP")
    k3d = yaml.safe_load((quickstart / "k3d.yaml").read_text())
    assert k3d["ports"][0]["port"].endswith(f":{node_port}:{node_port}/udp")
    assert k3d["ports"][0]["nodeFilters"] == ["server:0"]


def _kind_check(config: Path) -> subprocess.CompletedProcess[str]:
    """Decode a kind config strictly into kind's Go types (deploy/quickstart/check, built by
    `make build-quickstart-check`)."""
    found = subprocess.run(
        ["bash", str(ROOT / "deploy/quickstart/build-check.sh"), "--check"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert found.returncode == 0, found.stderr
    return subprocess.run(
        [found.stdout.strip(), str(config)], capture_output=True, text=True, check=False
    )


def test_the_kind_checker_refuses_a_misspelt_field(tmp_path: Path) -> None:
    config = (ROOT / "deploy/quickstart/kind.yaml").read_text()
    assert "extraPortMappings" in config
    misspelt = tmp_path / "kind.yaml"
    misspelt.write_text(config.replace("extraPortMappings", "extraPortMapping"))
    checked = _kind_check(misspelt)
    assert checked.returncode == 1
    assert "extraPortMapping" in checked.stderr


def _fleet_doc(rendered: str) -> dict[str, Any]:
    (fleet,) = [d for d in yaml.safe_load_all(rendered) if d and d["kind"] == "Fleet"]
    return fleet


def test_decimal_fields_can_be_set_with_set(kube_cluster: KubeCluster, tmp_path: Path) -> None:
    """`helm --set` keeps 0.3 a string; the chart makes it the number the CRD wants."""
    rendered = kube_cluster.helm(
        "template", "t", CHART, "--set", "fleet.create=true",
        "--set", "fleet.spec.resources.horizonFactor=0.3",
        "--set", "fleet.spec.nmpc.samplingTime=0.2", "--set", "fleet.spec.nmpc.timeBudget=0.15",
        "--set", "fleet.spec.nmpc.weights.Qdu={5,5,1.5}",
    ).stdout  # fmt: skip
    fleet = _fleet_doc(rendered)
    assert fleet["spec"]["resources"]["horizonFactor"] == 0.3
    assert fleet["spec"]["nmpc"]["samplingTime"] == 0.2
    assert fleet["spec"]["nmpc"]["weights"]["Qdu"] == [5, 5, 1.5]
    assert fleet["spec"]["nmpc"]["solver"] == "sqp-corridor", "strings stay strings"
    kube_cluster.kubectl("apply", "-f", str(ROOT / "deploy/crds"))
    kube_cluster.wait_established()
    manifest = tmp_path / "fleet.yaml"
    manifest.write_text(yaml.safe_dump({**fleet, "metadata": {"name": "decimals"}}))
    kube_cluster.kubectl("apply", "--dry-run=server", "-n", "default", "-f", str(manifest))
    refused = kube_cluster.helm(
        "template", "t", CHART, "--set", "fleet.spec.nmpc.samplingTime=fast", check=False
    )
    assert refused.returncode != 0 and "/fleet/spec/nmpc/samplingTime" in refused.stderr


def test_an_existing_link_key_secret_keeps_rendered_manifests_stable(
    kube_cluster: KubeCluster,
) -> None:
    """GitOps renders with `helm template`, where the chart's own random key changes every
    time; naming an existing Secret renders no key at all, the same manifests every time."""

    def secrets_in(rendered: str) -> list[dict[str, Any]]:
        return [d for d in yaml.safe_load_all(rendered) if d and d["kind"] == "Secret"]

    generated = [kube_cluster.helm("template", "t", CHART).stdout for _ in range(2)]
    assert [len(secrets_in(text)) for text in generated] == [2, 2]  # link and command keys
    assert generated[0] != generated[1], "a fresh random key each render"
    pinned = [
        kube_cluster.helm(
            "template", "t", CHART, "--set", "proxy.linkKeySecret=robots",
            "--set", "proxy.createCommandKey=false",
        ).stdout
        for _ in range(2)
    ]  # fmt: skip
    assert pinned[0] == pinned[1] and secrets_in(pinned[0]) == []
    (proxy,) = [
        d
        for d in yaml.safe_load_all(pinned[0])
        if d and d["kind"] == "Deployment" and d["metadata"]["name"] == "t-proxy"
    ]
    env = proxy["spec"]["template"]["spec"]["containers"][0]["env"]
    refs = [e["valueFrom"]["secretKeyRef"]["name"] for e in env if "valueFrom" in e]
    assert refs == ["robots", "demo-command-key"]

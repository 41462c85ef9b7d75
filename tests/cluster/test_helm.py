"""`helm install` of charts/cnmpc-fleet on the local control plane (helm built with it)."""

from __future__ import annotations

import base64
from pathlib import Path
from typing import Any

import pytest
import yaml
from operator_support import wait_until

from cnmpc_fleet.cluster.handle import KubeCluster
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


def test_the_chart_rbac_is_the_deploy_rbac(kube_cluster: KubeCluster) -> None:
    rendered = list(yaml.safe_load_all(kube_cluster.helm("template", "t", CHART).stdout))
    deploy = [
        *yaml.safe_load_all((ROOT / "deploy/operator/rbac.yaml").read_text()),
        *yaml.safe_load_all((ROOT / "deploy/planner/planner.yaml").read_text()),
    ]
    for kind in ("ClusterRole", "Role"):
        (chart_role,) = [d for d in rendered if d and d["kind"] == kind]
        (deploy_role,) = [d for d in deploy if d and d["kind"] == kind]
        assert chart_role["rules"] == deploy_role["rules"], kind


def _link_key(cluster: KubeCluster) -> bytes:
    secret = cluster.kubectl_json("-n", NAMESPACE, "get", "secret", "fleet-a-link-key")
    return base64.b64decode(secret["data"]["link.key"])


def _pod_nodes(cluster: KubeCluster) -> dict[str, str] | None:
    pods: list[dict[str, Any]] = cluster.kubectl_json("-n", NAMESPACE, "get", "pods")["items"]
    nodes = {
        p["metadata"]["labels"]["app.kubernetes.io/name"]: p["spec"].get("nodeName", "")
        for p in pods
    }
    return nodes if len(nodes) == 3 and all(nodes.values()) else None


def test_install_upgrade_uninstall_on_the_control_plane(kube_cluster: KubeCluster) -> None:
    cluster = kube_cluster
    install = ("fleet-a", CHART, "-n", NAMESPACE, "--create-namespace")
    cluster.helm("install", *install, "--set", "fleet.create=true", "--set", "fleet.spec.agents=4")
    try:
        assert wait_until(lambda: _pod_nodes(cluster), 60, "system pods scheduled") == {
            "cnmpc-fleet-operator": "worker-3",
            "cnmpc-fleet-proxy": "worker-3",
            "cnmpc-fleet-planner": "worker-3",
        }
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

        cluster.helm(
            "upgrade", *install[:2], "-n", NAMESPACE, "--reuse-values",
            "--set", "fleet.spec.agents=7",
        )  # fmt: skip
        assert cluster.kubectl_json("-n", NAMESPACE, "get", "fleet", "demo")["spec"]["agents"] == 7
        assert _link_key(cluster) == key, "the robots' key survives an upgrade"
    finally:
        cluster.helm("uninstall", "fleet-a", "-n", NAMESPACE, "--wait", check=False)
    remaining = cluster.kubectl_json("-n", NAMESPACE, "get", "deployments,services,secrets")
    assert [item["metadata"]["name"] for item in remaining["items"]] == []
    cluster.kubectl("delete", "namespace", NAMESPACE, "--wait=false", check=False)

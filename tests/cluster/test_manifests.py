"""`kubectl apply -f deploy/...` works on the local cluster, and system pods use the small node."""

from __future__ import annotations

import secrets
from pathlib import Path

import pytest
from operator_support import wait_until

from cnmpc_fleet.spec import manifests
from local_cluster.handle import KubeCluster

pytestmark = pytest.mark.cluster
ROOT = Path(__file__).resolve().parents[2]
DEPLOY = ROOT / "deploy"
NAMESPACE = manifests.NAMESPACE
KWOK_NODES = {"worker-1", "worker-2", "worker-3"}


def test_deploy_is_the_chart_rendered_with_its_defaults(kube_cluster: KubeCluster) -> None:
    """`deploy/` says nothing the chart does not: `make deploy` renders it, this renders again."""
    rendered = manifests.render(kube_cluster.bin_dir / "helm")
    on_disk = {
        str(path.relative_to(DEPLOY)): path.read_text()
        for path in sorted(DEPLOY.rglob("*.yaml"))
        if path.relative_to(DEPLOY).parts[0] not in {"crds", "local-cluster", "quickstart"}
    }
    assert sorted(on_disk) == sorted(rendered), "a file in deploy/ the chart does not render"
    for relative, text in rendered.items():
        assert on_disk[relative] == text, f"deploy/{relative} differs: run `make deploy`"


def test_deploy_manifests_apply_and_the_operator_lands_on_a_kwok_node(
    kube_cluster: KubeCluster,
) -> None:
    cluster = kube_cluster
    cluster.kubectl("apply", "-f", str(ROOT / "deploy/crds"))
    cluster.wait_established()
    cluster.kubectl("apply", "-f", str(ROOT / "deploy/operator/namespace.yaml"))
    cluster.kubectl("apply", "-f", str(ROOT / "deploy/operator/serviceaccount.yaml"))
    cluster.kubectl("apply", "-f", str(ROOT / "deploy/operator/rbac.yaml"))
    cluster.kubectl("apply", "-f", str(ROOT / "deploy/operator/deployment.yaml"))
    cluster.kubectl("apply", "--dry-run=server", "-f", str(ROOT / "deploy/examples/fleet.yaml"))
    try:

        def operator_node() -> str | None:
            pods = cluster.kubectl_json(
                "-n", NAMESPACE, "get", "pods", "-l", "app.kubernetes.io/name=cnmpc-fleet-operator"
            )["items"]
            return next((p["spec"].get("nodeName") for p in pods), None)

        # No node selector by default: any node that takes it (a kwok node here; the real
        # node is tainted for pods that ask for it).
        assert wait_until(operator_node, 60, "operator pod scheduled") in KWOK_NODES
    finally:
        cluster.kubectl("-n", NAMESPACE, "delete", "deployment", "demo-operator", check=False)


def test_the_proxy_manifests_apply_with_the_key_secret_and_land_on_a_kwok_node(
    kube_cluster: KubeCluster, tmp_path: Path
) -> None:
    cluster = kube_cluster
    key_file = tmp_path / "link.key"
    key_file.write_text(secrets.token_hex(32) + "\n")
    cluster.kubectl(
        "-n", NAMESPACE, "create", "secret", "generic", "demo-link-key",
        f"--from-file=link.key={key_file}",
    )  # fmt: skip
    cluster.kubectl("apply", "-f", str(ROOT / "deploy/operator/namespace.yaml"))
    cluster.kubectl("apply", "-f", str(ROOT / "deploy/proxy"))
    try:

        def proxy_pod() -> dict | None:
            pods = cluster.kubectl_json(
                "-n", NAMESPACE, "get", "pods", "-l", "app.kubernetes.io/name=cnmpc-fleet-proxy"
            )["items"]
            return next((p for p in pods if p["spec"].get("nodeName")), None)

        pod = wait_until(proxy_pod, 60, "proxy pod scheduled")
        assert pod["spec"]["nodeName"] in KWOK_NODES
        volumes = {v["name"]: v for v in pod["spec"]["volumes"]}
        env = {e["name"]: e for e in pod["spec"]["containers"][0]["env"]}
        key_ref = env["FLEET_LINK_KEY"]["valueFrom"]["secretKeyRef"]
        assert (key_ref["name"], key_ref["key"]) == ("demo-link-key", "link.key")
        assert "emptyDir" in volumes["state"]
        service = cluster.kubectl_json("-n", NAMESPACE, "get", "service", "demo-proxy")
        agents = next(p for p in service["spec"]["ports"] if p["name"] == "agents")
        assert (agents["protocol"], agents["nodePort"]) == ("UDP", 30900)
    finally:
        cluster.kubectl("delete", "-f", str(ROOT / "deploy/proxy"), check=False)
        cluster.kubectl("-n", NAMESPACE, "delete", "secret", "demo-link-key", check=False)


def test_the_planner_may_read_and_patch_its_fleet_and_nothing_else(
    kube_cluster: KubeCluster,
) -> None:
    cluster = kube_cluster
    cluster.kubectl("apply", "-f", str(ROOT / "deploy/crds"))
    cluster.kubectl("apply", "-f", str(ROOT / "deploy/operator/namespace.yaml"))
    cluster.kubectl("apply", "-f", str(ROOT / "deploy/planner"))
    planner = f"system:serviceaccount:{NAMESPACE}:demo-planner"
    try:

        def can(*request: str) -> bool:
            done = cluster.kubectl("auth", "can-i", *request, "-n", NAMESPACE, f"--as={planner}",
                                   check=False)  # fmt: skip
            return done.stdout.strip() == "yes"

        assert can("get", "fleets.cnmpc.io/demo") and can("patch", "fleets.cnmpc.io/demo")
        assert not can("patch", "fleets.cnmpc.io/other"), "only its own Fleet"
        assert not can("delete", "fleets.cnmpc.io/demo") and not can("list", "deployments")

        def planner_node() -> str | None:
            pods = cluster.kubectl_json(
                "-n", NAMESPACE, "get", "pods", "-l", "app.kubernetes.io/name=cnmpc-fleet-planner"
            )["items"]
            nodes = [p["spec"].get("nodeName") for p in pods]
            return next((node for node in nodes if node), None)

        assert wait_until(planner_node, 60, "planner pod scheduled") in KWOK_NODES
    finally:
        cluster.kubectl("delete", "-f", str(ROOT / "deploy/planner"), check=False)

"""Least privilege: the operator, run as its ServiceAccount, uses exactly what rbac.yaml grants.

The apiserver's audit log (ServiceAccount requests at Metadata level) records every call the
operator makes; the test drives a scenario that exercises each code path, then compares.
"""

from __future__ import annotations

import datetime
import json
from pathlib import Path
from typing import Any

import pytest
import yaml
from operator_support import (
    OperatorProcess,
    apply_fleet,
    condition,
    deployments,
    fleet_status,
    new_namespace,
    wait_until,
)

from local_cluster.handle import KubeCluster
from local_cluster.local import AUDIT_LOG

pytestmark = [pytest.mark.cluster, pytest.mark.slow]
ROOT = Path(__file__).resolve().parents[2]
USER = "system:serviceaccount:fleets:demo-operator"
Grant = tuple[str, str, str]


def granted(rbac_file: Path) -> set[Grant]:
    """Expand the ClusterRole's rules into (apiGroup, resource, verb) triples."""
    role = next(d for d in yaml.safe_load_all(rbac_file.read_text()) if d["kind"] == "ClusterRole")
    return {
        (group, resource, verb)
        for rule in role["rules"]
        for group in rule["apiGroups"]
        for resource in rule["resources"]
        for verb in rule["verbs"]
    }


def used(audit_log: Path, since: str) -> tuple[set[Grant], list[dict[str, Any]]]:
    """Return the (apiGroup, resource, verb) the operator called since ``since``, and denials."""
    calls: set[Grant] = set()
    denied: list[dict[str, Any]] = []
    for line in audit_log.read_text().splitlines():
        entry = json.loads(line)
        if entry["user"]["username"] != USER or entry["requestReceivedTimestamp"] < since:
            continue
        ref = entry.get("objectRef")
        if ref is None:
            continue
        resource = ref["resource"] + (f"/{ref['subresource']}" if ref.get("subresource") else "")
        code = entry.get("responseStatus", {}).get("code")
        calls.add((ref.get("apiGroup", ""), resource, entry["verb"]))
        if entry["verb"] == "patch" and code == 201:
            calls.add((ref.get("apiGroup", ""), resource, "create"))  # apply that created
        if code == 403:
            denied.append(entry)
    return calls, denied


def service_account_kubeconfig(cluster: KubeCluster, path: Path) -> Path:
    token = cluster.kubectl(
        "-n", "fleets", "create", "token", "demo-operator", "--duration=1h"
    ).stdout.strip()
    path.write_text(
        yaml.safe_dump(
            {
                "apiVersion": "v1",
                "kind": "Config",
                "current-context": "operator",
                "clusters": [
                    {
                        "name": "local",
                        "cluster": {
                            "server": cluster.info.server,
                            "certificate-authority": str(cluster.info.state_dir / "pki" / "ca.crt"),
                        },
                    }
                ],
                "users": [{"name": "operator", "user": {"token": token}}],
                "contexts": [
                    {"name": "operator", "context": {"cluster": "local", "user": "operator"}}
                ],
            }
        )
    )
    return path


def test_operator_uses_exactly_the_granted_verbs(kube_cluster: KubeCluster, tmp_path: Path) -> None:
    cluster = kube_cluster
    cluster.kubectl("apply", "-f", str(ROOT / "deploy/crds"))
    for manifest in ("namespace.yaml", "serviceaccount.yaml", "rbac.yaml"):
        cluster.kubectl("apply", "-f", str(ROOT / "deploy/operator" / manifest))
    since = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%dT%H:%M:%S.%fZ")
    namespace = new_namespace(cluster)
    kubeconfig = service_account_kubeconfig(cluster, tmp_path / "sa.kubeconfig")
    operator = OperatorProcess(kubeconfig, namespace, tmp_path / "operator.log").start()
    try:
        apply_fleet(cluster, namespace, "fleet", {"agents": 10})
        wait_until(
            lambda: len(deployments(cluster, namespace)) == 2,
            60,
            lambda: f"two controllers\n{operator.log()}",
        )
        cluster.kubectl("-n", namespace, "delete", "deployment", "fleet-cnmpc-2")
        wait_until(lambda: len(deployments(cluster, namespace)) == 2, 30, "drift repaired")
        apply_fleet(
            cluster,
            namespace,
            "fleet",
            {"agents": 10, "resources": {"cpuMin": 40, "cpuMax": 40, "cpuCap": 64}},
        )
        wait_until(
            lambda: (
                condition(fleet_status(cluster, namespace, "fleet"), "Degraded").get("status")
                == "True"
            ),
            30,
            "Degraded",
        )
        apply_fleet(cluster, namespace, "fleet", {"agents": 0})
        wait_until(lambda: not deployments(cluster, namespace), 60, "scale to zero")
    finally:
        operator.stop()
    calls, denied = used(cluster.info.state_dir / AUDIT_LOG, since)
    assert not denied, f"calls the RBAC rules refuse: {denied[:3]}"
    rules = granted(ROOT / "deploy/operator/rbac.yaml")
    assert calls - rules == set(), "used but not granted"
    assert rules - calls == set(), "granted but never used"

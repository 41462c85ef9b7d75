"""Helpers for operator tests: run `fleet operator` as a real process, poll the cluster."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import yaml

from local_cluster.handle import KubeCluster

T = TypeVar("T")
ROOT = Path(__file__).resolve().parents[2]


class OperatorProcess:
    """`fleet operator --namespace NS` in a subprocess, with its log kept for failures."""

    def __init__(
        self, kubeconfig: Path, namespace: str, log: Path, extra: tuple[str, ...] = ()
    ) -> None:
        self.kubeconfig, self.namespace, self.log_path = kubeconfig, namespace, log
        self.extra = extra
        self.process: subprocess.Popen[bytes] | None = None

    def start(self) -> OperatorProcess:
        env = {**os.environ, "KUBECONFIG": str(self.kubeconfig)}
        with self.log_path.open("ab") as log:
            self.process = subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "fleet_app.cli.main",
                    "operator",
                    "--namespace",
                    self.namespace,
                    *self.extra,
                ],
                stdout=log,
                stderr=subprocess.STDOUT,
                env=env,
                start_new_session=True,
            )
        return self

    def kill(self) -> None:
        """SIGKILL, as a crash would."""
        if self.process and self.process.poll() is None:
            os.killpg(self.process.pid, signal.SIGKILL)
            self.process.wait(timeout=30)

    def stop(self) -> None:
        if self.process and self.process.poll() is None:
            os.killpg(self.process.pid, signal.SIGTERM)
            try:
                self.process.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.kill()

    def log(self) -> str:
        return self.log_path.read_text(errors="replace")[-6000:]


def wait_until(
    probe: Callable[[], T | None], timeout: float = 60.0, what: str | Callable[[], str] = ""
) -> T:
    """Poll ``probe`` until it returns a truthy value; fail with ``what`` after ``timeout``
    (a callable is called then, so that a log in the message is the log at the failure)."""
    deadline = time.monotonic() + timeout
    last: T | None = None
    while time.monotonic() < deadline:
        last = probe()
        if last:
            return last
        time.sleep(0.2)
    said = what() if callable(what) else what
    raise AssertionError(f"timed out after {timeout}s waiting for {said}; last={last!r}")


def wait_for_cpu_raise(
    cluster: KubeCluster, namespace: str, fleet: str, timeout: float, what: Callable[[], str]
) -> dict[str, Any]:
    """The Fleet's status once its adaptive block holds a CPU boost."""
    return wait_until(
        lambda: (
            s
            if (s := fleet_status(cluster, namespace, fleet))
            .get("adaptive", {})
            .get("cpuBoostMillicores")
            else None
        ),
        timeout,
        what,
    )


def new_namespace(cluster: KubeCluster) -> str:
    name = f"t-{uuid.uuid4().hex[:8]}"
    cluster.kubectl("create", "namespace", name)
    return name


def fleet_manifest(name: str, namespace: str, spec: dict[str, Any]) -> str:
    return yaml.safe_dump(
        {
            "apiVersion": "cnmpc.io/v1alpha1",
            "kind": "Fleet",
            "metadata": {"name": name, "namespace": namespace},
            "spec": spec,
        }
    )


def apply_fleet(cluster: KubeCluster, namespace: str, name: str, spec: dict[str, Any]) -> None:
    cluster.kubectl("apply", "-f", "-", input=fleet_manifest(name, namespace, spec))


def deployments(cluster: KubeCluster, namespace: str) -> list[dict[str, Any]]:
    items: list[dict[str, Any]] = cluster.kubectl_json("-n", namespace, "get", "deployments")[
        "items"
    ]
    return items


def agents_of(deployment: dict[str, Any]) -> list[int]:
    text = deployment["metadata"]["annotations"]["cnmpc.io/agents"]
    return [int(agent) for agent in text.split(",") if agent]


def fleet_status(cluster: KubeCluster, namespace: str, name: str) -> dict[str, Any]:
    status: dict[str, Any] = cluster.kubectl_json("-n", namespace, "get", "fleet", name).get(
        "status", {}
    )
    return status


def condition(status: dict[str, Any], kind: str) -> dict[str, Any]:
    return next((c for c in status.get("conditions", []) if c["type"] == kind), {})


def fleet_plan(*args: str) -> dict[str, Any]:
    result = subprocess.run(
        [sys.executable, "-m", "fleet_app.cli.main", "plan", *args],
        capture_output=True,
        text=True,
        check=True,
        timeout=60,
    )
    plan: dict[str, Any] = json.loads(result.stdout)
    return plan

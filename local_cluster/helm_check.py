"""The chart's `helm test` check: the release's operator and proxy answer their probes.

Run in the test pod as ``python -m local_cluster.helm_check --namespace NS
--release NAME``. It finds the release's operator and proxy pods through the API (no DNS
or Service proxy needed, so it works on the local cluster and on kind alike) and GETs each
pod's ``/healthz`` at its own IP and named port. Exit 0 only when every one answers 200.
"""

from __future__ import annotations

import argparse
import json
import sys
import urllib.error
import urllib.request
from collections.abc import Sequence
from typing import Any

CHECKS = (
    ("cnmpc-fleet-operator", "health", "/healthz"),
    ("cnmpc-fleet-proxy", "metrics", "/healthz"),
)
"""(app.kubernetes.io/name, container port name, path) of every pod that must answer."""


def named_port(pod: dict[str, Any], name: str) -> int | None:
    """The containerPort called ``name`` in any container of the pod."""
    for container in pod["spec"]["containers"]:
        for port in container.get("ports") or []:
            if port.get("name") == name:
                return int(port["containerPort"])
    return None


def probe(url: str) -> tuple[int, str]:
    try:
        with urllib.request.urlopen(url, timeout=5) as response:
            return response.status, response.read(200).decode(errors="replace")
    except urllib.error.HTTPError as err:
        return err.code, str(err)
    except OSError as err:
        return 0, str(err)


def check(namespace: str, release: str, pods: Any) -> list[str]:
    """Return one failure line per pod that does not answer (empty: all healthy)."""
    failures: list[str] = []
    for app, port_name, path in CHECKS:
        selector = f"app.kubernetes.io/name={app},app.kubernetes.io/instance={release}"
        found = json.loads(
            pods.list_namespaced_pod(
                namespace, label_selector=selector, _preload_content=False
            ).data
        )["items"]
        if not found:
            failures.append(f"{app}: no pod")
        for pod in found:
            port = named_port(pod, port_name)
            ip = pod.get("status", {}).get("podIP")
            name = pod["metadata"]["name"]
            if port is None or not ip:
                failures.append(f"{name}: no IP or no port {port_name!r}")
                continue
            status, body = probe(f"http://{ip}:{port}{path}")
            print(f"{name}: GET http://{ip}:{port}{path} -> {status}", flush=True)
            if status != 200:
                failures.append(f"{name}: {path} answered {status} ({body})")
    return failures


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--namespace", required=True)
    parser.add_argument("--release", required=True)
    args = parser.parse_args(argv)
    from kubernetes import client, config

    config.load_incluster_config()
    failures = check(args.namespace, args.release, client.CoreV1Api())
    for line in failures:
        print(f"FAIL {line}", file=sys.stderr)
    return 1 if failures else 0


if __name__ == "__main__":
    raise SystemExit(main())

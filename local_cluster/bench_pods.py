"""`fleet bench pods`: a Fleet's CNMPC pods on the local cluster's real node, Running and Ready.

For each run it applies a Fleet (`kubectl apply`) whose pods select the real node, and
times two moments from the apply: every CNMPC pod Running (the kubelet started the image's
`fleet cnmpc`), and every pod Ready through its real readiness probe once odometry flows
(this process publishes every agent's odometry on DDS from the moment the pods run, as
the proxy would; `/readyz` answers 200 after the first valid solution). Then it deletes
the Fleet and waits until its pods are gone. The operator runs as a local process; the
node's discovery server as a pod (`node_discovery`), through which the pods and this process
find each other.

Needs `fleet cluster up` and `fleet image build` (the image on the node).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import subprocess
import sys
import time
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import Any

from cnmpc_fleet.bench.report import print_table, summary, write_json
from cnmpc_fleet.cli_support.argtypes import bounded_int
from local_cluster import image, local, node_discovery
from local_cluster import node as real_node
from local_cluster.kubectl import Kubectl, KubectlError

Progress = Callable[[str], None]
FLEET = "bench-pods"
RESOURCES = {
    "cpuMin": 0.1,
    "cpuPerAgent": 0.02,
    "cpuMax": 0.4,
    "memMin": 192.0,
    "memPerAgent": 16.0,
    "memMax": 512.0,
}
"""Eq. 1-2 constants that fit the Fleet's controllers on the 2-core node."""


def add_bench(subparsers: Any) -> None:
    """Register ``pods`` under ``fleet bench``."""
    parser = subparsers.add_parser(
        "pods", help="Fleet apply to CNMPC pods Running and Ready on the real node"
    )
    parser.add_argument(
        "--agents", type=bounded_int(1, 70), default=10, help="agents of the Fleet (default 10)"
    )
    parser.add_argument(
        "--repeats",
        type=bounded_int(1, 20),
        default=3,
        help="runs, one after the other (default 3)",
    )
    parser.add_argument(
        "--out", type=Path, default=Path("results"), metavar="DIR", help="where the JSON goes"
    )
    parser.set_defaults(func=_main)


def _main(args: argparse.Namespace) -> int:
    try:
        result = run(args.agents, args.repeats, lambda line: print(line, flush=True))
    except (RuntimeError, local.ClusterError) as err:
        print(f"fleet bench pods: error: {err}", file=sys.stderr)
        return 1
    path = write_json(result, args.out, "bench-pods")
    rows = [
        [name, f"{stats['median']:.1f} s", f"{stats['max']:.1f} s", stats["count"]]
        for name, stats in result["summary"].items()
    ]
    print_table(
        f"{args.agents} agents, {result['controllers']} CNMPC pods on {real_node.NODE_NAME}",
        ["from kubectl apply to", "median", "max", "runs"],
        rows,
    )
    print(path)
    return 0


def fleet_manifest(namespace: str, agents: int) -> str:
    return json.dumps(
        {
            "apiVersion": "cnmpc.io/v1alpha1",
            "kind": "Fleet",
            "metadata": {"name": FLEET, "namespace": namespace},
            "spec": {
                "agents": agents,
                "agentMax": 7,
                "pods": {
                    "nodeSelector": real_node.NODE_SELECTOR,
                    "discovery": node_discovery.DISCOVERY_SERVER,
                },
                "resources": RESOURCES,
            },
        }
    )


def fleet_pods(kubectl: Kubectl, namespace: str, fleet: str) -> list[dict[str, Any]]:
    """The pods of one Fleet's controllers that are not being deleted."""
    items = kubectl.json("-n", namespace, "get", "pods", "-l", f"cnmpc.io/fleet={fleet}")
    return [p for p in items["items"] if not p["metadata"].get("deletionTimestamp")]


def is_ready(pod: dict[str, Any]) -> bool:
    conditions = pod.get("status", {}).get("conditions") or []
    return any(c["type"] == "Ready" and c["status"] == "True" for c in conditions)


def wait_for(probe: Callable[[], Any], timeout: float, what: str, poll: float = 0.2) -> Any:
    """Poll ``probe`` until it returns something truthy, and return that."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        found = probe()
        if found:
            return found
        time.sleep(poll)
    raise RuntimeError(f"timed out after {timeout:.0f}s waiting for {what}")


def _one_run(
    kubectl: Kubectl, namespace: str, agents: int, progress: Progress
) -> tuple[float, float, int]:
    started = time.monotonic()
    kubectl("apply", "-f", "-", input=fleet_manifest(namespace, agents))
    expected: list[int] = []

    def all_running() -> bool:
        status = kubectl.json("-n", namespace, "get", "fleet", FLEET).get("status", {})
        expected[:] = [status.get("controllerCount", 0)]
        pods = fleet_pods(kubectl, namespace, FLEET)
        running = [p for p in pods if p.get("status", {}).get("phase") == "Running"]
        return bool(expected[0]) and len(running) == expected[0] == len(pods)

    wait_for(all_running, 600, "every CNMPC pod Running")
    running = time.monotonic() - started
    progress(f"[bench pods] {expected[0]} CNMPC pods Running after {running:.1f}s")
    with node_discovery.odometry_feed(range(1, agents + 1)):
        wait_for(
            lambda: all(is_ready(p) for p in fleet_pods(kubectl, namespace, FLEET)),
            600,
            "every CNMPC pod Ready",
        )
        ready = time.monotonic() - started
    progress(f"[bench pods] ... and Ready after {ready:.1f}s (odometry from {running:.1f}s)")
    kubectl("-n", namespace, "delete", "fleet", FLEET, "--wait=true")
    wait_for(lambda: not fleet_pods(kubectl, namespace, FLEET), 300, "the pods gone")
    return running, ready, expected[0]


def run(agents: int, repeats: int, progress: Progress) -> dict[str, Any]:
    """Measure ``repeats`` runs; return the JSON result."""
    info = local.up(progress=progress)
    reference = image.image_reference()
    key = image.build_key()
    archive = image.archive_path(key)
    if not archive.exists():
        raise RuntimeError(
            f"no image of this checkout (inputs {key[:16]}): run `fleet image build`"
        )
    local.ensure_image(archive, reference, image.marker_reference(reference, key), info.state_dir)
    kubectl = Kubectl(info)
    repo = Path(__file__).resolve().parents[1]
    kubectl("apply", "-f", str(repo / "deploy/crds"))
    namespace = f"bench-pods-{uuid.uuid4().hex[:6]}"
    kubectl("create", "namespace", namespace)
    node_discovery.start(info, namespace)
    progress(f"[bench pods] the discovery server runs on {node_discovery.DISCOVERY_SERVER}")
    env = {**os.environ, "KUBECONFIG": str(info.kubeconfig)}
    operator = subprocess.Popen(
        [sys.executable, "-m", "fleet_app.cli.main", "operator", "--namespace", namespace],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=env,
    )
    runs: list[dict[str, float]] = []
    controllers = 0
    try:
        for index in range(repeats):
            running, ready, controllers = _one_run(kubectl, namespace, agents, progress)
            runs.append({"run": index, "running_s": running, "ready_s": ready})
    finally:
        operator.terminate()
        operator.wait(timeout=30)
        with contextlib.suppress(KubectlError, subprocess.SubprocessError):
            kubectl("delete", "namespace", namespace, "--wait=false")
    return {
        "bench": "pods",
        "agents": agents,
        "controllers": controllers,
        "node": real_node.NODE_NAME,
        "runs": runs,
        "summary": {
            "all CNMPC pods Running": summary([r["running_s"] for r in runs]),
            "all Ready (odometry flowing)": summary([r["ready_s"] for r in runs]),
        },
    }

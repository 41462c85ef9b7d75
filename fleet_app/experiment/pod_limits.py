"""`fleet bench pod-limits`: a real CNMPC pod per agent count on the real node, under Eq. 1's limit.

For each agent count it applies a one-controller Fleet (agentMax = the count) whose pod runs on
the local cluster's real node with the CPU request and limit Eq. 1 gives (the kubelet turns
the limit into the container's CFS quota, read back from its cgroup). Odometry flows from a
child process as the proxy would send it; once the pod is Ready and warmed up, it measures
over a window: the controller's own solve-time p95 (``/fleet/controller_status``, its last
300 solves), its deadline misses and solves, and the CPU the container used (``cpuacct``).

Two switches reproduce the starvation the full experiment met (`local_cluster.cpu_weights`):
``--host-load K`` runs K busy loops in this process's cgroup (the host's root one), at its nice
value, while it measures, as the host's own processes would compete; ``--unweighted`` puts the pods'
cgroup back to the kernel's default weight (1024 cpu.shares) meanwhile, as before the
cluster's parts had weights. Measure both ways to see what the weights do.

It also says whether this machine has the cores the Fleet's limits need: for each count, the
sum of its controllers' limits at the experiment's agentMax, and during a make-before-break
migration from the previous count (old and new pods side by side).

Needs `fleet cluster up` (started if not running) and `fleet image build`.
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
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import yaml

from cnmpc_fleet.bench.report import print_table, write_json
from cnmpc_fleet.cli_support.argtypes import bounded_int
from cnmpc_fleet.spec.parse import parse_spec
from fleet_app.experiment.cores import cores_lines, fleet_limit_cores, migration_cores
from local_cluster import cpu_weights, image, local, node_discovery, status_listen
from local_cluster import node as real_node
from local_cluster.bench_pods import fleet_pods, is_ready, wait_for
from local_cluster.busy_loops import busy_loops
from local_cluster.kubectl import Kubectl

Progress = Callable[[str], None]
FLEET = "pod-limits"
ROOT = Path(__file__).resolve().parents[2]
LOCAL_VALUES = ROOT / "deploy" / "local-cluster" / "values-local.yaml"
HTTP_PORT = 18600
WARM_UP_SECONDS = 5.0
CFS_PERIOD_US = 100_000
DEFAULT_SHARES = 1024


def local_resources() -> dict[str, Any]:
    """Eq. 1-2's constants of values-local.yaml (what `fleet experiment --cluster` uses)."""
    values = yaml.safe_load(LOCAL_VALUES.read_text())
    return dict(values["fleet"]["spec"]["resources"])


def add_bench(subparsers: Any) -> None:
    """Register ``pod-limits`` under ``fleet bench``."""
    parser = subparsers.add_parser(
        "pod-limits",
        help="a CNMPC pod per agent count on the real node under Eq. 1's CPU limit: p95, misses",
    )
    parser.add_argument(
        "--agents",
        default="1,4,7",
        metavar="N[,N...]",
        help="agent counts, one pod each (default 1,4,7)",
    )
    parser.add_argument(
        "--seconds",
        type=bounded_int(5, 300),
        default=30,
        help="measuring window per count, after Ready and a warm-up (default 30)",
    )
    parser.add_argument(
        "--host-load",
        type=bounded_int(0, 16),
        default=0,
        metavar="K",
        help="busy loops in the host's root cgroup while measuring (default 0)",
    )
    parser.add_argument(
        "--unweighted",
        action="store_true",
        help="the pods' cgroup at the kernel's default 1024 shares while measuring",
    )
    parser.add_argument(
        "--resources",
        type=Path,
        metavar="YAML",
        help="a Fleet spec fragment with `resources:` (e.g. what `fleet calibrate --limits` "
        "prints); default: deploy/local-cluster/values-local.yaml's",
    )
    parser.add_argument(
        "--agent-max",
        type=bounded_int(1, 70),
        default=7,
        help="the experiment's agentMax, for the cores check (default 7)",
    )
    parser.add_argument(
        "--image-archive",
        type=Path,
        metavar="TAR",
        help="the image build to run (default: this checkout's, from the image cache)",
    )
    parser.add_argument(
        "--out", type=Path, default=Path("results"), metavar="DIR", help="where the JSON goes"
    )
    parser.set_defaults(func=_main)


def parse_counts(text: str) -> list[int]:
    """``1,4,7`` -> [1, 4, 7]; a clear error for anything else."""
    try:
        counts = [int(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise SystemExit(
            f"fleet bench pod-limits: --agents {text!r}: comma-separated counts"
        ) from None
    if not counts or any(c < 1 or c > 70 for c in counts):
        raise SystemExit(f"fleet bench pod-limits: --agents {text!r}: counts in 1..70")
    return counts


def _resources(path: Path | None) -> dict[str, Any]:
    if path is None:
        return local_resources()
    loaded = yaml.safe_load(path.read_text())
    found = (loaded or {}).get("resources") or (loaded or {}).get("spec", {}).get("resources")
    if not isinstance(found, dict):
        raise SystemExit(f"fleet bench pod-limits: --resources {path}: no `resources:` mapping")
    return dict(found)


def _main(args: argparse.Namespace) -> int:
    counts = parse_counts(args.agents)
    resources = _resources(args.resources)
    try:
        result = run(
            counts,
            resources,
            seconds=args.seconds,
            host_load=args.host_load,
            unweighted=args.unweighted,
            agent_max=args.agent_max,
            image_archive=args.image_archive,
            progress=lambda line: print(line, flush=True),
        )
    except (RuntimeError, local.ClusterError) as err:
        print(f"fleet bench pod-limits: error: {err}", file=sys.stderr)
        return 1
    name = "bench-pod-limits" + ("-unweighted" if args.unweighted else "")
    name += f"-load{args.host_load}" if args.host_load else ""
    path = write_json(result, args.out, name)
    rows = [
        [
            r["agents"],
            f"{r['request_cores']:.2f} / {r['limit_cores']:.2f}",
            f"{r['quota_cores']:.2f}",
            f"{r['cores_used']:.2f}",
            f"{r['p95_ms']:.1f} ms ({r['p95_over_ts']:.2f} Ts)",
            f"{r['deadline_misses']} / {r['solves']}",
        ]
        for r in result["runs"]
    ]
    weights = "default 1024" if args.unweighted else str(result["pods_shares"])
    print_table(
        f"one CNMPC pod on {real_node.NODE_NAME}: host load {args.host_load} busy loop(s), "
        f"pods' cpu.shares {weights}, {args.seconds} s each",
        ["agents", "request / limit", "CFS quota", "cores used", "solve p95", "misses / solves"],
        rows,
    )
    for line in result["cores_check"]:
        print(line)
    print(path)
    return 0


def fleet_manifest(namespace: str, agents: int, resources: dict[str, Any]) -> str:
    """One controller for ``agents`` agents on the real node."""
    return json.dumps(
        {
            "apiVersion": "cnmpc.io/v1alpha1",
            "kind": "Fleet",
            "metadata": {"name": FLEET, "namespace": namespace},
            "spec": {
                "agents": agents,
                "agentMax": agents,
                "pods": {
                    "nodeSelector": real_node.NODE_SELECTOR,
                    "discovery": node_discovery.DISCOVERY_SERVER,
                    "httpPort": HTTP_PORT,
                },
                "resources": resources,
            },
        }
    )


def limits_of_fleet(agents: int, agent_max: int, resources: dict[str, Any]) -> float:
    """The sum of the CPU limits [cores] of a Fleet of ``agents`` at ``agent_max`` (pure)."""
    model = parse_spec({"agents": agents, "resources": resources}).resources
    return fleet_limit_cores(agents, agent_max, model)


def cores_check(
    counts: Sequence[int], agent_max: int, resources: dict[str, Any], cores: int
) -> list[str]:
    """Plain lines: the limits each count's Fleet needs, and during a migration (pure)."""
    model = parse_spec({"agents": max(counts), "resources": resources}).resources
    return cores_lines(migration_cores(sorted(counts), agent_max, model, cores), agent_max)


@contextlib.contextmanager
def statuses() -> Iterator[list[dict[str, Any]]]:
    """Every ``/fleet/controller_status`` (with the monotonic time it came) while the block
    runs, from `local_cluster.status_listen` in a child process (a discovery-server client)."""
    seen: list[dict[str, Any]] = []
    with status_listen.listening(seen.append):
        yield seen


@contextlib.contextmanager
def pods_shares(state_dir: Path, shares: int | None) -> Iterator[int | None]:
    """The pods' cgroup at ``shares`` while the block runs (None: as it is); yields the
    weight it has meanwhile."""
    group = cpu_weights.group(state_dir, "pods", 0)
    hierarchy = cpu_weights.cpu_hierarchy()
    path = None if hierarchy is None else hierarchy / group.name.lstrip("/") / "cpu.shares"
    if path is None or not path.exists():
        yield None
        return
    saved = path.read_text().strip()
    if shares is not None:
        path.write_text(str(shares))
    try:
        yield int(path.read_text())
    finally:
        path.write_text(saved)


def _container_cgroup(state_dir: Path, hierarchy: str, container_id: str) -> Path:
    top = Path("/sys/fs/cgroup") / hierarchy / real_node.cgroup_root(state_dir).lstrip("/")
    found = [p for p in top.rglob(container_id) if p.is_dir()]
    if not found:
        raise RuntimeError(f"no {hierarchy} cgroup of container {container_id[:12]} under {top}")
    return found[0]


def _measure(
    kubectl: Kubectl,
    info: local.ClusterInfo,
    namespace: str,
    agents: int,
    resources: dict[str, Any],
    seconds: float,
    loops: int,
    shares: int | None,
    progress: Progress,
) -> dict[str, Any]:
    kubectl("apply", "-f", "-", input=fleet_manifest(namespace, agents, resources))
    with node_discovery.odometry_feed(range(1, agents + 1)), statuses() as seen:
        (pod,) = wait_for(
            lambda: [p for p in fleet_pods(kubectl, namespace, FLEET) if is_ready(p)] or None,
            600,
            f"the {agents}-agent CNMPC pod Ready",
            poll=0.5,
        )
        container = pod["spec"]["containers"][0]
        request = container["resources"]["requests"]["cpu"]
        limit = container["resources"]["limits"]["cpu"]
        container_id = pod["status"]["containerStatuses"][0]["containerID"].split("//")[-1]
        quota_us = int(
            (
                _container_cgroup(info.state_dir, "cpu", container_id) / "cpu.cfs_quota_us"
            ).read_text()
        )
        usage = _container_cgroup(info.state_dir, "cpuacct", container_id) / "cpuacct.usage"
        time.sleep(WARM_UP_SECONDS)
        with busy_loops(loops), pods_shares(info.state_dir, shares) as held:
            start, used_from = time.monotonic(), int(usage.read_text())
            time.sleep(seconds)
            end, used_to = time.monotonic(), int(usage.read_text())
        inside = [s for s in seen if start <= s["at"] <= end and s["controller"] == "cnmpc-1"]
        if len(inside) < 2:
            raise RuntimeError(f"fewer than two controller statuses from the pod in {seconds} s")
    kubectl("-n", namespace, "delete", "fleet", FLEET, "--wait=true")
    wait_for(lambda: not fleet_pods(kubectl, namespace, FLEET), 300, "the pod gone", poll=0.5)
    first, last = inside[0], inside[-1]
    sampling_time = parse_spec({"agents": agents}).nmpc.sampling_time
    row = {
        "agents": agents,
        "request_cores": _cores(request),
        "limit_cores": _cores(limit),
        "quota_cores": quota_us / CFS_PERIOD_US if quota_us > 0 else float("inf"),
        "pods_shares": held,
        "cores_used": (used_to - used_from) / 1e9 / (end - start),
        "p95_ms": last["p95"] * 1e3,
        "p95_over_ts": last["p95"] / sampling_time,
        "deadline_misses": last["deadline_misses"] - first["deadline_misses"],
        "solves": last["solves"] - first["solves"],
        "seconds": end - start,
    }
    progress(f"[pod-limits] {json.dumps(row)}")
    return row


def _cores(quantity: str) -> float:
    return float(quantity[:-1]) / 1000 if quantity.endswith("m") else float(quantity)


def run(
    counts: Sequence[int],
    resources: dict[str, Any],
    *,
    seconds: float,
    host_load: int,
    unweighted: bool,
    agent_max: int,
    progress: Progress,
    image_archive: Path | None = None,
) -> dict[str, Any]:
    """Measure one pod per count; return the JSON result."""
    load_at_start = os.getloadavg()
    info = local.up(progress=progress)
    reference = image.image_reference()
    key = image.build_key()
    archive = image.archive_path(key)
    if image_archive is not None:
        archive, key = image_archive, image_archive.stem.removeprefix("cnmpc-fleet-")
    if not archive.exists():
        raise RuntimeError(
            f"no image of this checkout (inputs {key[:16]}): run `fleet image build`"
        )
    local.ensure_image(archive, reference, image.marker_reference(reference, key), info.state_dir)
    kubectl = Kubectl(info)
    kubectl("apply", "-f", str(ROOT / "deploy/crds"))
    namespace = f"pod-limits-{uuid.uuid4().hex[:6]}"
    kubectl("create", "namespace", namespace)
    node_discovery.start(info, namespace)
    env = {**os.environ, "KUBECONFIG": str(info.kubeconfig)}
    operator = subprocess.Popen(
        [sys.executable, "-m", "fleet_app.cli.main", "operator", "--namespace", namespace],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=env,
    )
    shares = DEFAULT_SHARES if unweighted else None
    runs = []
    try:
        for count in counts:
            runs.append(
                _measure(
                    kubectl, info, namespace, count, resources, seconds, host_load, shares, progress
                )
            )
    finally:
        operator.terminate()
        operator.wait(timeout=30)
        try:
            node_discovery.stop(info, namespace)
            kubectl("delete", "namespace", namespace, "--wait=false")
        except (RuntimeError, subprocess.SubprocessError) as err:  # DiscoveryError too
            progress(f"[pod-limits] could not clean up namespace {namespace}: {err}")
    cores = os.cpu_count() or 1
    return {
        "bench": "pod-limits",
        "node": real_node.NODE_NAME,
        "resources": resources,
        "host_load_loops": host_load,
        "unweighted": unweighted,
        "pods_shares": runs[0]["pods_shares"] if runs else None,
        "load_average": {"start": list(load_at_start), "end": list(os.getloadavg())},
        "runs": runs,
        "cores_check": cores_check(counts, agent_max, resources, cores),
    }

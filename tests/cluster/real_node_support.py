"""Helpers for tests on the local cluster's real node: the image, odometry, pods, cgroups."""

from __future__ import annotations

import os
from collections import defaultdict
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cnmpc_fleet.contracts import FLEET_LABEL
from local_cluster import image, local, node_discovery, status_listen
from local_cluster import node as real_node
from local_cluster.bench_pods import RESOURCES as SMALL_RESOURCES
from local_cluster.busy_loops import busy_loops
from local_cluster.handle import KubeCluster

ROOT = Path(__file__).resolve().parents[2]
REAL_PODS = {"nodeSelector": real_node.NODE_SELECTOR, "discovery": node_discovery.DISCOVERY_SERVER}


def real_fleet_spec(agents: int, http_port: int = 18000, network: str = "host") -> dict[str, Any]:
    """A Fleet spec whose CNMPC pods run on the real node and meet through its discovery server.

    Two Fleets on one node's host network need different ``pods.httpPort`` ranges.
    """
    pods = {**REAL_PODS, "httpPort": http_port, "network": network}
    return {"agents": agents, "agentMax": 7, "pods": pods, "resources": SMALL_RESOURCES}


IMAGE_ARCHIVE_ENV = "CNMPC_FLEET_IMAGE_ARCHIVE"
"""An image build to test instead of this checkout's (e.g. one whose pods' code is this
checkout's while only host-side files changed since): like `fleet experiment --image-archive`."""


def image_archive() -> Path | None:
    """The archive :data:`IMAGE_ARCHIVE_ENV` names, or None (this checkout's build)."""
    given = os.environ.get(IMAGE_ARCHIVE_ENV)
    return Path(given) if given else None


def put_image_on_node(cluster: KubeCluster) -> str:
    """Import this checkout's image build (or :func:`image_archive`'s) into the node; fail
    clearly when it is not built."""
    key = image.build_key(ROOT)
    archive = image.archive_path(key)
    if (given := image_archive()) is not None:
        archive, key = given, given.stem.removeprefix("cnmpc-fleet-")
    if not archive.exists():
        raise AssertionError(
            f"the image of this checkout (inputs {key[:16]}) is not built: run `make image` "
            "(`fleet image build`) before the cluster tests"
        )
    reference = image.image_reference()
    local.ensure_image(
        archive, reference, image.marker_reference(reference, key), cluster.info.state_dir
    )
    return reference


@contextmanager
def odometry_flowing(agents: range, rate: float = 20.0) -> Iterator[None]:
    """Publish every agent's odometry on DDS, as the proxy would: a client of the node's
    discovery server (the pods' only way to find it: they are its clients too), in the
    pods' ROS domain (0: they set none), from a child process (`node_discovery.odometry_feed`).
    """
    with node_discovery.odometry_feed(list(agents), rate):
        yield


def pods(cluster: KubeCluster, namespace: str) -> list[dict[str, Any]]:
    items: list[dict[str, Any]] = cluster.kubectl_json("-n", namespace, "get", "pods")["items"]
    return items


def fleet_pods(cluster: KubeCluster, namespace: str, fleet: str) -> list[dict[str, Any]]:
    """The CNMPC pods of one Fleet (not the namespace's discovery server or other pods)."""
    selector = f"{FLEET_LABEL}={fleet}"
    listed = cluster.kubectl_json("-n", namespace, "get", "pods", "-l", selector)
    items: list[dict[str, Any]] = listed["items"]
    return items


def is_ready(pod: dict[str, Any]) -> bool:
    conditions = pod.get("status", {}).get("conditions") or []
    return any(c["type"] == "Ready" and c["status"] == "True" for c in conditions)


def pod_agents(pod: dict[str, Any]) -> list[int]:
    args = pod["spec"]["containers"][0]["args"]
    return [int(a) for a in args[args.index("--agent-ids") + 1].split(",")]


def pod_port(pod: dict[str, Any]) -> int:
    return int(pod["spec"]["containers"][0]["ports"][0]["containerPort"])


def container_id(pod: dict[str, Any]) -> str:
    statuses = pod.get("status", {}).get("containerStatuses") or []
    return str(statuses[0]["containerID"]).removeprefix("containerd://")


def container_cgroup(hierarchy: str, pod: dict[str, Any], cluster: KubeCluster) -> Path:
    """The container's cgroup directory in one cgroup v1 hierarchy (under the node's root)."""
    root = Path("/sys/fs/cgroup") / hierarchy / real_node.cgroup_root(cluster.info.state_dir)[1:]
    found = list(root.rglob(container_id(pod)))
    assert len(found) == 1, f"cgroup of {pod['metadata']['name']} in {root}: {found}"
    return found[0]


@contextmanager
def busy_loop_in(cgroup: Path, loops: int = 3, above: int = 10) -> Iterator[list[int]]:
    """``loops`` busy loops (children of the test) moved into a container's cgroup v1 ``cpu``
    directory, ``above`` nice levels above its first process's priority: they share that
    container's CFS quota with the container's own processes, which get little of it, as
    beside a CPU-hungry sidecar. Killed on exit, before the pod may go."""
    first = int((cgroup / "cgroup.procs").read_text().split()[0])
    nice = max(os.getpriority(os.PRIO_PROCESS, first) - above, -20)
    with busy_loops(loops, nice=nice, cgroup=cgroup) as pids:
        yield pids


@dataclass(frozen=True)
class StatusSample:
    at: float
    generation: int
    p95: float
    deadline_misses: int
    solves: int


@contextmanager
def controller_statuses() -> Iterator[dict[tuple[str, int], list[StatusSample]]]:
    """Collect every ``/fleet/controller_status`` of the pods' ROS domain.

    Keyed by (controller, generation): a re-partition may keep a controller's name.
    """
    samples: dict[tuple[str, int], list[StatusSample]] = defaultdict(list)

    def take(status: dict[str, Any]) -> None:
        sample = StatusSample(
            status["at"],
            status["generation"],
            status["p95"],
            status["deadline_misses"],
            status["solves"],
        )
        samples[(status["controller"], sample.generation)].append(sample)

    with status_listen.listening(take):
        yield samples

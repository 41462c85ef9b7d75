"""The real node's Fast DDS discovery server: where the local cluster's ROS pods meet.

The cluster's network namespace has no cluster DNS and no kube-proxy, so the discovery
Service's name (``<fleet>-discovery.<namespace>.svc``) resolves nowhere. The server runs
instead as the chart's discovery Deployment on the real node's host network, and every ROS
participant is given the node's IP and the server's port, :data:`DISCOVERY_SERVER`: the
chart's pods through ``discovery.host`` (deploy/local-cluster/values-local.yaml), a Fleet's
CNMPC pods through ``spec.pods.discovery``, and a client in the namespace (the tests,
`fleet bench pods`) through :func:`odometry_feed`. Pods on the bridge network
(``pods.network: pod``) reach the same address through their gateway. The server holds its
UDP port on the node, so one runs per node (a second one stays Pending on the host port).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from cnmpc_fleet.contracts import DISCOVERY_PORT, POD_TRANSPORTS, POD_TRANSPORTS_ENV
from cnmpc_fleet.ros.dds_env import DISCOVERY_SERVER_ENV, USER_CHOICES
from local_cluster import image, node
from local_cluster.kubectl import Kubectl
from local_cluster.local import (
    LOCAL_CLUSTER_DIR,
    REPO_ROOT,
    ClusterInfo,
    ensure_image,
    image_present,
)

DISCOVERY_SERVER = f"{node.NODE_IP}:{DISCOVERY_PORT}"
"""``ROS_DISCOVERY_SERVER`` of every ROS participant of the local cluster."""
VALUES = LOCAL_CLUSTER_DIR / "values-local.yaml"
CHART = REPO_ROOT / "charts" / "cnmpc-fleet"
NAME = "node"
"""The release name the server is rendered for: the Deployment ``node-discovery``."""
SELECTOR = "app.kubernetes.io/name=cnmpc-fleet-discovery"
POD_DOMAIN = "0"
"""The pods' ROS domain: they set no ROS_DOMAIN_ID."""


class DiscoveryError(RuntimeError):
    """The node's discovery server could not be rendered or did not start."""


def manifests(helm: Path) -> str:
    """The chart's discovery Deployment and Service, rendered with the local cluster's values."""
    result = subprocess.run(
        [
            str(helm),
            "template",
            NAME,
            str(CHART),
            "-f",
            str(VALUES),
            "--show-only",
            "templates/discovery.yaml",
            "--set",
            f"fleet.name={NAME}",
        ],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    if result.returncode != 0:
        raise DiscoveryError(f"helm template of the discovery server: {result.stderr.strip()}")
    return result.stdout


def start(info: ClusterInfo, namespace: str, timeout: float = 180.0) -> str:
    """Run the server in ``namespace`` on the real node; return its pod's name once Running.

    It runs from this checkout's image, which is imported into the node first (`fleet image
    build` must have built it). A server that does not run in time is deleted again, so it
    does not hold the node's port for the next one, and the error says what its pod waits on.
    """
    _put_image_on_node(info)
    Kubectl(info)("-n", namespace, "apply", "-f", "-", input=manifests(info.bin_dir / "helm"))
    deadline = time.monotonic() + timeout
    pods: list[dict[str, Any]] = []
    while time.monotonic() < deadline:
        pods = _pods(info, namespace)
        running = [p for p in pods if p.get("status", {}).get("phase") == "Running"]
        if running:
            return str(running[0]["metadata"]["name"])
        time.sleep(0.5)
    waiting = [
        (p.get("status", {}).get("phase"), p.get("status", {}).get("containerStatuses"))
        for p in pods
    ]
    stop(info, namespace)
    raise DiscoveryError(
        f"the discovery server in {namespace} was not Running after {timeout:.0f}s "
        f"(removed again); its pods: {waiting}"
    )


def _put_image_on_node(info: ClusterInfo) -> None:
    """The image on the node: as it is when the caller already imported one (maybe another
    build, `--image-archive`), else this checkout's build."""
    reference = image.image_reference()
    if image_present(info.state_dir, reference):
        return
    key = image.build_key()
    archive = image.archive_path(key)
    if not archive.exists():
        raise DiscoveryError(
            f"the image of this checkout (inputs {key[:16]}) is not built: run `fleet image build`"
        )
    ensure_image(archive, reference, image.marker_reference(reference, key), info.state_dir)


def stop(info: ClusterInfo, namespace: str, timeout: float = 120.0) -> None:
    """Delete the server and wait until its pod is gone (it frees the node's port)."""
    name = f"{NAME}-discovery"
    Kubectl(info)("-n", namespace, "delete", "deployment,service", name, "--ignore-not-found")
    deadline = time.monotonic() + timeout
    while _pods(info, namespace):
        if time.monotonic() > deadline:
            raise DiscoveryError(
                f"the discovery server in {namespace} still runs after {timeout:.0f}s"
            )
        time.sleep(0.5)


def _pods(info: ClusterInfo, namespace: str) -> list[dict[str, Any]]:
    listed = json.loads(Kubectl(info)("-n", namespace, "get", "pods", "-l", SELECTOR, "-o", "json"))
    items: list[dict[str, Any]] = listed["items"]
    return items


def client_env(environ: Mapping[str, str]) -> dict[str, str]:
    """``environ`` made that of a client of the node's discovery server in the pods' domain,
    on UDP like the pods (no loopback profile, no other discovery choice)."""
    env = {name: value for name, value in environ.items() if name not in USER_CHOICES}
    env.update(
        {
            DISCOVERY_SERVER_ENV: DISCOVERY_SERVER,
            POD_TRANSPORTS_ENV: POD_TRANSPORTS,
            "ROS_DOMAIN_ID": POD_DOMAIN,
        }
    )
    return env


@contextmanager
def client_environment() -> Iterator[None]:
    """This process's environment made :func:`client_env` while the block runs, restored after:
    for child processes started in the block (an operator with ``--adaptive``). A participant
    created in this process takes it only if this process made none before: Fast DDS loads its
    XML profiles (the loopback one, in a test session) once per process."""
    saved = dict(os.environ)
    try:
        os.environ.clear()
        os.environ.update(client_env(saved))
        yield
    finally:
        os.environ.clear()
        os.environ.update(saved)


@contextmanager
def odometry_feed(agents: Sequence[int], rate: float = 20.0) -> Iterator[None]:
    """Every agent's odometry on DDS while the block runs, from a child process that is a
    client of the node's discovery server (`local_cluster.odometry_feed`)."""
    with tempfile.TemporaryFile("w+") as errors:
        feed = subprocess.Popen(
            [sys.executable, "-m", "local_cluster.odometry_feed", "--rate", str(rate)]
            + [str(agent) for agent in agents],
            env=client_env(os.environ),
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=errors,
        )
        try:
            yield
            if feed.poll() is not None:
                errors.seek(0)
                raise DiscoveryError(f"the odometry feed exited {feed.returncode}: {errors.read()}")
        finally:
            feed.terminate()
            try:
                feed.wait(timeout=15)
            except subprocess.TimeoutExpired:
                feed.kill()
                feed.wait()

"""The local cluster's real worker node: containerd + runc + kubelet, pods that really run.

Configuration only (pure functions of the state dir), plus the host checks and cgroup
housekeeping the node needs; ``local.py`` starts and stops the processes. The facts behind
each setting (why ``failCgroupV1: false``, ``restrict_oom_score_adj``, the bridge CNI,
the extra node address) are in docs/architecture.md, "The local cluster's real node".
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import signal
import time
from dataclasses import dataclass
from pathlib import Path

NODE_NAME = "real-worker"
NODE_IP = "10.200.0.10"
"""The node's InternalIP: a /32 on ``lo`` inside the cluster's network namespace only."""
NODE_LABEL = "cnmpc-fleet.io/node"
NODE_LABEL_VALUE = "real"
NODE_SELECTOR = f"{NODE_LABEL}={NODE_LABEL_VALUE}"
"""Pods that select this label tolerate the same-named taint (the dedicated-node pattern)."""
KUBELET_PORT = 10250
KUBELET_HEALTHZ_PORT = 10248
SANDBOX_IMAGE = "localhost/cnmpc-fleet/pause:1"
CNI_BIN_DIR = Path("/usr/lib/cni")
CONTAINERD_SHIM_DIR = Path("/run/containerd")
"""containerd 1.6 hard-codes its shim sockets under /run/containerd/s: a tmpfs in the
cluster's mount namespace covers it, so the host's /run/containerd is never touched."""
K8S_NAMESPACE = "k8s.io"

PACKAGES = {
    "containerd": Path("/usr/bin/containerd"),
    "containerd (shim)": Path("/usr/bin/containerd-shim-runc-v2"),
    "runc": Path("/usr/sbin/runc"),
    "containernetworking-plugins": CNI_BIN_DIR / "bridge",
    "containernetworking-plugins (IPAM)": CNI_BIN_DIR / "host-local",
}
"""Debian package -> a file it installs that the node needs."""
APT_LINE = "apt-get install -y containerd runc containernetworking-plugins"


class NodeSetupError(RuntimeError):
    """The host lacks something the real node needs; the message says what to install."""


def missing_packages() -> list[str]:
    """The Debian packages whose files the real node needs but cannot find."""
    return sorted({name.split(" ")[0] for name, path in PACKAGES.items() if not path.exists()})


def check_packages() -> None:
    """Raise one clear line naming the apt command when a package is missing."""
    missing = missing_packages()
    if missing:
        raise NodeSetupError(
            f"the real node needs the Debian packages {', '.join(missing)}: run "
            f"`{APT_LINE}` (or `make cluster-setup`)"
        )


@dataclass(frozen=True)
class NodePaths:
    """Every file and directory of the node, all under ``<state>/node`` (gone with ``down``)."""

    root: Path

    @classmethod
    def of(cls, state_dir: Path) -> NodePaths:
        return cls(state_dir / "node")

    @property
    def containerd_config(self) -> Path:
        return self.root / "containerd.toml"

    @property
    def containerd_socket(self) -> Path:
        return self.root / "containerd.sock"

    @property
    def cni_conf_dir(self) -> Path:
        return self.root / "cni"

    @property
    def kubelet_config(self) -> Path:
        return self.root / "kubelet.yaml"

    @property
    def kubelet_kubeconfig(self) -> Path:
        return self.root / "kubelet.kubeconfig"

    @property
    def kubelet_root(self) -> Path:
        return self.root / "kubelet"

    @property
    def images(self) -> Path:
        return self.root / "images"


def cgroup_root(state_dir: Path) -> str:
    """The cgroup parent of this node's pods, distinct per state dir (two clusters coexist)."""
    digest = hashlib.sha256(str(state_dir).encode()).hexdigest()[:8]
    return f"/cnmpc-fleet-{digest}"


def containerd_config(paths: NodePaths) -> str:
    """containerd 1.6 (config version 2): all state under the node dir, CRI with runc.

    ``restrict_oom_score_adj``: root here lacks CAP_SYS_RESOURCE, so the sandbox's negative
    oom_score_adj would fail every container start (``can't get final child's PID``).
    ``netns_mounts_under_state_dir``: a pod's network namespace is bind-mounted under the
    node's state, not in the host's /run/netns.
    """
    q = json.dumps
    return f"""version = 2
root = {q(str(paths.root / "containerd" / "root"))}
state = {q(str(paths.root / "containerd" / "state"))}
disabled_plugins = ["io.containerd.snapshotter.v1.btrfs", "io.containerd.snapshotter.v1.zfs",
  "io.containerd.snapshotter.v1.devmapper", "io.containerd.snapshotter.v1.aufs",
  "io.containerd.internal.v1.tracing", "io.containerd.tracing.processor.v1.otlp"]

[grpc]
  address = {q(str(paths.containerd_socket))}

[plugins."io.containerd.internal.v1.opt"]
  path = {q(str(paths.root / "containerd" / "opt"))}

[plugins."io.containerd.grpc.v1.cri"]
  sandbox_image = {q(SANDBOX_IMAGE)}
  restrict_oom_score_adj = true
  netns_mounts_under_state_dir = true
  stream_server_address = "127.0.0.1"
  stream_server_port = "0"
  [plugins."io.containerd.grpc.v1.cri".cni]
    bin_dir = {q(str(CNI_BIN_DIR))}
    conf_dir = {q(str(paths.cni_conf_dir))}
  [plugins."io.containerd.grpc.v1.cri".containerd]
    snapshotter = "overlayfs"
    default_runtime_name = "runc"
    [plugins."io.containerd.grpc.v1.cri".containerd.runtimes.runc]
      runtime_type = "io.containerd.runc.v2"
      [plugins."io.containerd.grpc.v1.cri".containerd.runtimes.runc.options]
        BinaryName = {q(str(PACKAGES["runc"]))}
        Root = {q(str(paths.root / "runc"))}
        SystemdCgroup = false
"""


POD_SUBNET = "10.244.0.0/24"
"""The bridge network's addresses (``pods.network: pod``), inside the cluster namespace only."""
BRIDGE = "cni0"


def pod_network(paths: NodePaths) -> dict[str, object]:
    """The CNI network of pods that do not share the node's: a bridge with host-local IPAM.

    Each such pod gets its own network namespace and an address from :data:`POD_SUBNET` on
    the bridge ``cni0`` in the cluster's namespace, whose ``10.244.0.1`` is its gateway: the
    node's addresses (the apiserver, the discovery server on the host network) are local
    there, so no forwarding, NAT or iptables is needed. Host-network pods never touch it, but
    without a CNI config the node stays NotReady.
    """
    return {
        "cniVersion": "1.0.0",
        "name": "cnmpc-fleet-pods",
        "plugins": [
            {
                "type": "bridge",
                "bridge": BRIDGE,
                "isGateway": True,
                "ipMasq": False,
                "ipam": {
                    "type": "host-local",
                    "dataDir": str(paths.root / "cni-ipam"),
                    "ranges": [[{"subnet": POD_SUBNET}]],
                    "routes": [{"dst": "0.0.0.0/0"}],
                },
            }
        ],
    }


def kubelet_config(paths: NodePaths, state_dir: Path, ca_file: Path) -> dict[str, object]:
    """KubeletConfiguration for this machine (cgroup v1, no swap, a shared disk).

    Client certificates signed by the cluster CA only (anonymous off); the apiserver
    presents one (``--kubelet-client-certificate``) for logs and exec. Image GC is off so an
    imported image (nothing can be pulled here) is never collected. The disk thresholds are
    small absolute sizes, not percentages: on a large disk shared with other work, 2 % (5 GB
    of 252 GB) was reached, and the kubelet's reclaim then deleted the sandbox (pause) image
    and the imported CNMPC image, so no pod could start until the cluster was restarted.
    """
    return {
        "apiVersion": "kubelet.config.k8s.io/v1beta1",
        "kind": "KubeletConfiguration",
        "failCgroupV1": False,
        "cgroupDriver": "cgroupfs",
        "cgroupRoot": cgroup_root(state_dir),
        "address": "0.0.0.0",
        "port": KUBELET_PORT,
        "readOnlyPort": 0,
        "healthzBindAddress": "127.0.0.1",
        "healthzPort": KUBELET_HEALTHZ_PORT,
        "authentication": {
            "anonymous": {"enabled": False},
            "webhook": {"enabled": False},
            "x509": {"clientCAFile": str(ca_file)},
        },
        "authorization": {"mode": "AlwaysAllow"},
        "containerRuntimeEndpoint": f"unix://{paths.containerd_socket}",
        "podLogsDir": str(paths.root / "pod-logs"),
        "volumePluginDir": str(paths.root / "volume-plugins"),
        "registerWithTaints": [
            {"key": NODE_LABEL, "value": NODE_LABEL_VALUE, "effect": "NoSchedule"}
        ],
        "failSwapOn": False,
        "imageGCHighThresholdPercent": 100,
        "imageGCLowThresholdPercent": 99,
        "evictionHard": {
            "memory.available": "200Mi",
            "nodefs.available": "512Mi",
            "imagefs.available": "512Mi",
            "nodefs.inodesFree": "2%",
        },
        "serializeImagePulls": False,
        "shutdownGracePeriod": "0s",
        "maxPods": 110,
    }


def kubelet_args(paths: NodePaths) -> list[str]:
    """Flags that have no KubeletConfiguration field (identity, directories, labels)."""
    return [
        f"--config={paths.kubelet_config}",
        f"--kubeconfig={paths.kubelet_kubeconfig}",
        f"--root-dir={paths.kubelet_root}",
        f"--cert-dir={paths.kubelet_root / 'pki'}",
        f"--hostname-override={NODE_NAME}",
        f"--node-ip={NODE_IP}",
        f"--node-labels={NODE_SELECTOR},type=real",
        "--v=1",
    ]


def write_configs(paths: NodePaths, state_dir: Path, ca_file: Path) -> None:
    """Write containerd's, the CNI's and the kubelet's configuration files."""
    paths.root.mkdir(parents=True, exist_ok=True)
    paths.cni_conf_dir.mkdir(exist_ok=True)
    paths.containerd_config.write_text(containerd_config(paths))
    (paths.cni_conf_dir / "10-pods.conflist").write_text(json.dumps(pod_network(paths)))
    # JSON is YAML: no YAML writer needed.
    paths.kubelet_config.write_text(json.dumps(kubelet_config(paths, state_dir, ca_file)))


# --- cgroups -----------------------------------------------------------------

CGROUP_MOUNT = Path("/sys/fs/cgroup")


def _hierarchies() -> list[Path]:
    """The cgroup v1 hierarchy mounts (cpu, memory, ...), or the one v2 mount."""
    if (CGROUP_MOUNT / "cgroup.controllers").exists():
        return [CGROUP_MOUNT]
    return sorted(
        path
        for path in CGROUP_MOUNT.iterdir()
        if path.is_dir() and not path.is_symlink() and (path / "cgroup.procs").exists()
    )


def create_cgroup_root(state_dir: Path) -> None:
    """Create the pods' cgroup parent in every hierarchy (the kubelet refuses a missing one)."""
    name = cgroup_root(state_dir).lstrip("/")
    for hierarchy in _hierarchies():
        path = hierarchy / name
        path.mkdir(exist_ok=True)
        for knob in ("cpuset.cpus", "cpuset.mems"):
            parent = hierarchy / knob
            if parent.exists() and not (path / knob).read_text().strip():
                (path / knob).write_text(parent.read_text())


def cgroup_processes(state_dir: Path) -> set[int]:
    """Every process in the pods' cgroup tree."""
    name = cgroup_root(state_dir).lstrip("/")
    pids: set[int] = set()
    for hierarchy in _hierarchies():
        for procs in (hierarchy / name).rglob("cgroup.procs"):
            with contextlib.suppress(OSError):
                pids.update(int(line) for line in procs.read_text().split())
    return pids


def remove_cgroup_root(state_dir: Path, timeout: float = 20.0) -> list[str]:
    """Kill what is left in the pods' cgroups, then remove them deepest first.

    Returns the cgroups that could not be removed (empty when clean).
    """
    name = cgroup_root(state_dir).lstrip("/")
    deadline = time.monotonic() + timeout
    left: list[str] = []
    while True:
        for pid in cgroup_processes(state_dir):
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        left = []
        for hierarchy in _hierarchies():
            top = hierarchy / name
            if not top.exists():
                continue
            for path in sorted((p for p in top.rglob("*") if p.is_dir()), reverse=True):
                with contextlib.suppress(OSError):
                    path.rmdir()
            try:
                top.rmdir()
            except OSError:
                left.append(str(top))
        if not left or time.monotonic() > deadline:
            return left
        time.sleep(0.2)


def remove_node_dir(paths: NodePaths) -> None:
    """Remove the node's files once no mount of them remains (the mount namespace is gone)."""
    shutil.rmtree(paths.root, ignore_errors=True)

"""A real, local Kubernetes cluster for tests and demos, without Docker.

``up`` runs etcd, kube-apiserver, kube-controller-manager, kube-scheduler, the
kwok controller, containerd and a kubelet as plain processes (built from source
by ``deploy/local-cluster/build.sh``; containerd and runc from Debian), all inside
one private network namespace that has only loopback (``netns.py``). Three fake
worker nodes shaped like the paper's Table I are registered for scale (kwok
marks the pods placed on them Running and Ready; no container runs), and one
real node, ``real-worker``, whose pods really run (``node.py``). It is tainted
and labelled ``cnmpc-fleet.io/node=real``: only pods that ask for it land there.

The calling process joins the network namespace, so it (and every process it
starts) reaches the apiserver at 127.0.0.1; other processes enter it with
``fleet cluster exec -- CMD``.

The state directory (``$CNMPC_FLEET_STATE/cluster`` by default) holds the
PKI, kubeconfigs, logs, etcd data, the node's files and ``state.json`` (pids,
ports, bin dir). ``down`` stops every process it recorded there and every
process left in the namespace, removes the pods' cgroups and the directory.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import re
import shlex
import shutil
import signal
import ssl
import subprocess
import time
import urllib.error
import urllib.request
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from local_cluster import archive, cpu_weights, netns, node, pki

Progress = Callable[[str], None]

LOOPBACK = "127.0.0.1"
SERVICE_CIDR = "10.96.0.0/16"
SERVICE_IP = "10.96.0.1"
SERVICE_ACCOUNT_ISSUER = "https://kubernetes.default.svc.cluster.local"
KWOK_NODE_ANNOTATION = "kwok.x-k8s.io/node"
KWOK_NODE_SELECTOR = f"{KWOK_NODE_ANNOTATION}=fake"
ROLE_LABEL = "cnmpc-fleet.io/role"
COMPONENTS = (
    "etcd",
    "kube-apiserver",
    "kube-controller-manager",
    "kube-scheduler",
    "kwok",
    "containerd",
    "kubelet",
)
PORTS = {
    "etcd-client": 2379,
    "etcd-peer": 2380,
    "kube-apiserver": 443,
    "kube-controller-manager": 10257,
    "kube-scheduler": 10259,
    "kwok": 10247,
    "kubelet": node.KUBELET_HEALTHZ_PORT,
}
"""Fixed ports: the network namespace is the cluster's own. The apiserver serves 443 on every
address of the namespace, so in-cluster clients reach it at the ``kubernetes`` Service
address (also on ``lo``) without a kube-proxy."""
SYSTEM_BINARIES = {"containerd": "/usr/bin/containerd"}
STOP_GRACE_SECONDS = 10.0
POLL_SECONDS = 0.25

ERROR_LINE = re.compile(r'^(Error:|[EF]\d{4} )|"level":"(error|fatal|ERROR)"')

REPO_ROOT = Path(__file__).resolve().parents[1]
LOCAL_CLUSTER_DIR = REPO_ROOT / "deploy" / "local-cluster"


@dataclass(frozen=True)
class WorkerNode:
    """A fake worker node: name, Table I capacity and the role label value."""

    name: str
    cpu: str
    memory: str
    role: str
    pods: str = "110"


WORKER_NODES = (
    WorkerNode("worker-1", cpu="32", memory="460Gi", role="controllers"),
    WorkerNode("worker-2", cpu="16", memory="32Gi", role="controllers"),
    WorkerNode("worker-3", cpu="4", memory="8Gi", role="system"),
)


class ClusterError(RuntimeError):
    """The local cluster could not be built, started or reached."""


@dataclass(frozen=True)
class ClusterInfo:
    """Where a running local cluster is and how to reach it."""

    state_dir: Path
    kubeconfig: Path
    bin_dir: Path
    server: str
    ports: dict[str, int]
    pids: dict[str, int]
    started: bool = field(default=False, compare=False)
    """True when this ``up`` call started the cluster, False when it was already running."""

    holder: int = 0
    """The pid whose namespaces the cluster runs in (``netns.Namespaces``)."""

    @property
    def kubectl(self) -> Path:
        """The kubectl binary built together with the control plane."""
        return self.bin_dir / "kubectl"

    @property
    def namespaces(self) -> netns.Namespaces:
        return netns.Namespaces(self.holder)

    @property
    def containerd_socket(self) -> Path:
        return node.NodePaths.of(self.state_dir).containerd_socket


def default_state_dir() -> Path:
    """``${CNMPC_FLEET_STATE:-$HOME/.local/state/cnmpc-fleet}/cluster``."""
    root = os.environ.get("CNMPC_FLEET_STATE") or str(Path.home() / ".local/state/cnmpc-fleet")
    return Path(root) / "cluster"


def _resolve(state_dir: Path | None) -> Path:
    return (state_dir or default_state_dir()).expanduser().resolve()


def _state_file(state_dir: Path) -> Path:
    return state_dir / "state.json"


def _load_state(state_dir: Path) -> dict[str, Any] | None:
    try:
        data: dict[str, Any] = json.loads(_state_file(state_dir).read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return None
    return data


def _save_state(state_dir: Path, state: dict[str, Any]) -> None:
    tmp = _state_file(state_dir).with_suffix(".tmp")
    tmp.write_text(json.dumps(state, indent=2, sort_keys=True))
    tmp.replace(_state_file(state_dir))


@contextlib.contextmanager
def _locked(state_dir: Path) -> Iterator[None]:
    """Serialise up/down across processes; the lock file sits beside the state dir it guards."""
    state_dir.parent.mkdir(parents=True, exist_ok=True)
    with open(state_dir.parent / f".{state_dir.name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


class _Clock:
    """Elapsed seconds since ``up`` began, for progress lines."""

    def __init__(self, progress: Progress) -> None:
        self._start = time.monotonic()
        self._progress = progress

    def say(self, message: str) -> None:
        self._progress(f"[cluster] {message} ({time.monotonic() - self._start:.1f}s)")


# --- processes -------------------------------------------------------------


def _proc_state(pid: int) -> str | None:
    """The one-letter state from /proc/PID/stat, or None when there is no such process."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except (FileNotFoundError, ProcessLookupError):
        return None
    return stat.rsplit(")", 1)[1].split()[0]


def _is_our_process(pid: int, binary: str) -> bool:
    """Alive (not a zombie) and still running ``binary``, so a recycled pid is never signalled.

    The executable is checked as well as argv[0]: a process caught just after its exec (the
    parent's Popen has returned, the loader is still mapping its libraries, in D state on a
    slow disk) already has its new executable but no command line yet."""
    state = _proc_state(pid)
    if state is None or state in ("Z", "X"):
        return False
    try:
        argv0 = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0", 1)[0]
    except OSError:
        return False
    return argv0.decode(errors="replace") == binary or _runs_executable(pid, binary)


def _runs_executable(pid: int, binary: str) -> bool:
    try:
        return Path(os.readlink(f"/proc/{pid}/exe")) == Path(binary).resolve()
    except OSError:
        return False


def _reap(pid: int) -> None:
    """Collect the exit status if the process is our child, so it does not linger as a zombie."""
    with contextlib.suppress(ChildProcessError, OSError):
        os.waitpid(pid, os.WNOHANG)


def _child_env(home: Path | None = None) -> dict[str, str]:
    env = {key: value for key, value in os.environ.items() if key != "KUBECONFIG"}
    if home is not None:
        env["HOME"] = str(home)
    return env


def _spawn(
    argv: list[str],
    log: Path,
    env: dict[str, str],
    preexec: Callable[[], None] | None = None,
) -> int:
    """Start ``argv`` in its own session (so its process group id is its pid) logging to ``log``.

    ``preexec`` runs in the child before exec (entering the mount namespace).
    """
    log.parent.mkdir(parents=True, exist_ok=True)
    with open(log, "ab") as out:
        proc = subprocess.Popen(
            argv,
            stdin=subprocess.DEVNULL,
            stdout=out,
            stderr=subprocess.STDOUT,
            env=env,
            start_new_session=True,
            cwd=log.parent,
            preexec_fn=preexec,
        )
    return proc.pid


def _stop_process(pid: int, binary: str) -> None:
    """SIGTERM the process group, then SIGKILL it if it outlives the grace period."""
    if not _is_our_process(pid, binary):
        _reap(pid)
        return
    with contextlib.suppress(ProcessLookupError):
        os.killpg(pid, signal.SIGTERM)
    deadline = time.monotonic() + STOP_GRACE_SECONDS
    while time.monotonic() < deadline:
        _reap(pid)
        if not _is_our_process(pid, binary):
            _wait_exited(pid)
            return
        time.sleep(POLL_SECONDS)
    with contextlib.suppress(ProcessLookupError):
        os.killpg(pid, signal.SIGKILL)
    _wait_exited(pid)


def _wait_exited(pid: int, timeout: float = STOP_GRACE_SECONDS) -> None:
    """Wait until a process we signalled has finished exiting (gone or a zombie).

    An exiting process loses its cmdline before it becomes a zombie (its exit can take a
    while on a loaded machine, the holder's while its namespaces are torn down), so "no
    longer running ``binary``" does not yet mean gone."""
    deadline = time.monotonic() + timeout
    while _proc_state(pid) not in (None, "Z", "X") and time.monotonic() < deadline:
        time.sleep(POLL_SECONDS / 10)
        _reap(pid)
    _reap(pid)


def _log_excerpt(path: Path, errors: int = 5, tail: int = 10) -> str:
    """The first few lines that mention an error, then the last lines of the log.

    Both are needed: cobra prints the error first and then pages of usage text.
    Error lines are cobra's ``Error:``, klog's ``E``/``F`` lines and JSON error logs.
    """
    try:
        lines = path.read_text(errors="replace").splitlines()
    except FileNotFoundError:
        return "(no log)"
    flagged = [line for line in lines if ERROR_LINE.search(line)][:errors]
    return "\n".join([*flagged, "...", *lines[-tail:]])


# --- HTTP probes -------------------------------------------------------------


def _admin_tls(state_dir: Path) -> ssl.SSLContext:
    context = ssl.create_default_context(cafile=str(state_dir / "pki" / "ca.crt"))
    context.load_cert_chain(
        str(state_dir / "pki" / "admin.crt"), str(state_dir / "pki" / "admin.key")
    )
    return context


def _insecure_tls() -> ssl.SSLContext:
    """For the controller-manager and scheduler health ports, which serve self-signed certs."""
    context = ssl.SSLContext(ssl.PROTOCOL_TLS_CLIENT)
    context.check_hostname = False
    context.verify_mode = ssl.CERT_NONE
    return context


def _http(
    url: str, context: ssl.SSLContext | None = None, method: str = "GET", body: Any = None
) -> tuple[int, str]:
    """Return (status, body); (0, reason) when nothing answers."""
    data = None if body is None else json.dumps(body).encode()
    request = urllib.request.Request(url, data=data, method=method)
    if data is not None:
        request.add_header("Content-Type", "application/json")
    try:
        with urllib.request.urlopen(request, timeout=5, context=context) as response:
            return response.status, response.read().decode(errors="replace")
    except urllib.error.HTTPError as err:
        return err.code, err.read().decode(errors="replace")
    except (urllib.error.URLError, OSError) as err:
        return 0, str(err)


def _api(
    state_dir: Path, server: str, path: str, method: str = "GET", body: Any = None
) -> tuple[int, str]:
    return _http(server + path, _admin_tls(state_dir), method, body)


def _wait_until(
    check: Callable[[], bool], timeout: float, what: str, watch: list[tuple[int, str]]
) -> None:
    """Poll ``check`` until true; fail early when a watched (pid, binary) process has died."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if check():
            return
        for pid, binary in watch:
            if not _is_our_process(pid, binary):
                raise ClusterError(
                    f"{Path(binary).name} (pid {pid}) exited while waiting for {what}"
                )
        time.sleep(POLL_SECONDS)
    raise ClusterError(f"timed out after {timeout:.0f}s waiting for {what}")


# --- build -----------------------------------------------------------------


def check_host() -> None:
    """Raise one clear line naming what to install when a host package is missing."""
    try:
        node.check_packages()
    except node.NodeSetupError as err:
        raise ClusterError(str(err)) from None


def build_binaries(progress: Progress = print) -> Path:
    """Run build.sh (which skips what is already built) and return the bin dir it prints last."""
    script = LOCAL_CLUSTER_DIR / "build.sh"
    proc = subprocess.Popen(
        ["bash", str(script)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    assert proc.stderr is not None and proc.stdout is not None
    for line in proc.stderr:
        progress(line.rstrip("\n"))
    out = proc.stdout.read().strip().splitlines()
    if proc.wait() != 0 or not out:
        raise ClusterError(f"{script} failed with exit code {proc.returncode}")
    return Path(out[-1])


# --- configuration -----------------------------------------------------------


def _url(scheme: str, port: int) -> str:
    return f"{scheme}://{LOOPBACK}:{port}"


def _etcd_args(state_dir: Path, ports: dict[str, int]) -> list[str]:
    peer = _url("http", ports["etcd-peer"])
    client = _url("http", ports["etcd-client"])
    return [
        "--name=cnmpc-fleet",
        f"--data-dir={state_dir / 'etcd'}",
        f"--listen-client-urls={client}",
        f"--advertise-client-urls={client}",
        f"--listen-peer-urls={peer}",
        f"--initial-advertise-peer-urls={peer}",
        f"--initial-cluster=cnmpc-fleet={peer}",
        "--initial-cluster-state=new",
        "--unsafe-no-fsync",
        "--log-level=warn",
    ]


AUDIT_POLICY = "audit-policy.yaml"
AUDIT_LOG = "audit.log"
AUDIT_POLICY_TEXT = """\
# Requests by ServiceAccounts only, at Metadata level: enough for the RBAC test to see
# every (verb, resource) the operator calls, small enough to leave on.
apiVersion: audit.k8s.io/v1
kind: Policy
omitStages: ["RequestReceived"]
rules:
  - level: Metadata
    userGroups: ["system:serviceaccounts"]
  - level: None
"""


def _apiserver_args(state_dir: Path, ports: dict[str, int]) -> list[str]:
    """Secure port only, RBAC on, and the TokenRequest API enabled (issuer + signing key).

    ``--endpoint-reconciler-type=none``: the ``kubernetes`` Service's endpoints
    would be 127.0.0.1, which Endpoints validation rejects as loopback.
    """
    p = state_dir / "pki"
    return [
        "--bind-address=0.0.0.0",
        f"--advertise-address={LOOPBACK}",
        f"--secure-port={ports['kube-apiserver']}",
        f"--etcd-servers={_url('http', ports['etcd-client'])}",
        f"--tls-cert-file={p / 'apiserver.crt'}",
        f"--tls-private-key-file={p / 'apiserver.key'}",
        f"--client-ca-file={p / 'ca.crt'}",
        "--authorization-mode=Node,RBAC",
        f"--service-account-issuer={SERVICE_ACCOUNT_ISSUER}",
        f"--service-account-key-file={p / 'sa.pub'}",
        f"--service-account-signing-key-file={p / 'sa.key'}",
        f"--service-cluster-ip-range={SERVICE_CIDR}",
        "--endpoint-reconciler-type=none",
        f"--requestheader-client-ca-file={p / 'front-proxy-ca.crt'}",
        f"--requestheader-allowed-names={pki.FRONT_PROXY_CLIENT}",
        "--requestheader-username-headers=X-Remote-User",
        "--requestheader-group-headers=X-Remote-Group",
        "--requestheader-extra-headers-prefix=X-Remote-Extra-",
        f"--proxy-client-cert-file={p / 'front-proxy-client.crt'}",
        f"--proxy-client-key-file={p / 'front-proxy-client.key'}",
        "--kubelet-preferred-address-types=InternalIP",
        f"--kubelet-client-certificate={p / 'apiserver-kubelet-client.crt'}",
        f"--kubelet-client-key={p / 'apiserver-kubelet-client.key'}",
        "--allow-privileged=true",
        "--profiling=false",
        f"--audit-policy-file={state_dir / AUDIT_POLICY}",
        f"--audit-log-path={state_dir / AUDIT_LOG}",
        "--audit-log-maxsize=100",
        "--audit-log-maxbackup=1",
    ]


def _delegated_serving_args(state_dir: Path, name: str, port: int) -> list[str]:
    kubeconfig = state_dir / f"{name}.kubeconfig"
    return [
        f"--kubeconfig={kubeconfig}",
        f"--authentication-kubeconfig={kubeconfig}",
        f"--authorization-kubeconfig={kubeconfig}",
        f"--bind-address={LOOPBACK}",
        f"--secure-port={port}",
        "--leader-elect=false",
    ]


def _controller_manager_args(state_dir: Path, ports: dict[str, int]) -> list[str]:
    """All default controllers (deployment, replicaset, garbage collector, SA tokens, ...).

    ``--flex-volume-plugin-dir`` keeps it from creating /usr/libexec/kubernetes/...
    """
    p = state_dir / "pki"
    return [
        *_delegated_serving_args(
            state_dir, "kube-controller-manager", ports["kube-controller-manager"]
        ),
        "--controllers=*",
        "--use-service-account-credentials=true",
        f"--service-account-private-key-file={p / 'sa.key'}",
        f"--root-ca-file={p / 'ca.crt'}",
        f"--cluster-signing-cert-file={p / 'ca.crt'}",
        f"--cluster-signing-key-file={p / 'ca.key'}",
        f"--service-cluster-ip-range={SERVICE_CIDR}",
        f"--flex-volume-plugin-dir={state_dir / 'flexvolume'}",
    ]


def _scheduler_args(state_dir: Path, ports: dict[str, int]) -> list[str]:
    return _delegated_serving_args(state_dir, "kube-scheduler", ports["kube-scheduler"])


def _kwok_args(state_dir: Path, ports: dict[str, int]) -> list[str]:
    """Manage only annotated nodes; serve kwok's kubelet-like API on loopback."""
    port = ports["kwok"]
    return [
        f"--kubeconfig={state_dir / 'kubeconfig'}",
        f"--config={LOCAL_CLUSTER_DIR / 'kwok' / 'stages.yaml'}",
        "--manage-all-nodes=false",
        f"--manage-nodes-with-annotation-selector={KWOK_NODE_SELECTOR}",
        f"--node-ip={LOOPBACK}",
        f"--node-port={port}",
        f"--server-address={LOOPBACK}:{port}",
        "--node-lease-duration-seconds=40",
    ]


def _containerd_args(state_dir: Path, ports: dict[str, int]) -> list[str]:
    return [f"--config={node.NodePaths.of(state_dir).containerd_config}"]


def _kubelet_args(state_dir: Path, ports: dict[str, int]) -> list[str]:
    return node.kubelet_args(node.NodePaths.of(state_dir))


ARGS: dict[str, Callable[[Path, dict[str, int]], list[str]]] = {
    "etcd": _etcd_args,
    "kube-apiserver": _apiserver_args,
    "kube-controller-manager": _controller_manager_args,
    "kube-scheduler": _scheduler_args,
    "kwok": _kwok_args,
    "containerd": _containerd_args,
    "kubelet": _kubelet_args,
}
IN_MOUNT_NAMESPACE = ("containerd", "kubelet")
"""These two (and every container) also run in the cluster's private mount namespace."""


def _ctr(state_dir: Path, *args: str, timeout: float = 600) -> subprocess.CompletedProcess[str]:
    """Run containerd's ``ctr`` against the node's containerd, in the Kubernetes namespace."""
    socket_path = node.NodePaths.of(state_dir).containerd_socket
    return subprocess.run(
        ["ctr", f"--address={socket_path}", f"--namespace={node.K8S_NAMESPACE}", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
    )


def _health_check(name: str, state_dir: Path, ports: dict[str, int]) -> Callable[[], bool]:
    """A probe that is true once the component ``name`` serves its health endpoint."""
    if name == "etcd":
        return lambda: '"true"' in _http(_url("http", ports["etcd-client"]) + "/health")[1]
    if name == "kube-apiserver":
        server = _url("https", ports[name])
        return lambda: _api(state_dir, server, "/readyz") == (200, "ok")
    if name in ("kwok", "kubelet"):
        return lambda: _http(_url("http", ports[name]) + "/healthz")[0] == 200
    if name == "containerd":
        return lambda: _ctr(state_dir, "version", timeout=10).returncode == 0
    return lambda: _http(_url("https", ports[name]) + "/healthz", _insecure_tls())[0] == 200


def _prepare(state_dir: Path, bin_dir: Path) -> dict[str, Any]:
    """Create the state dir with PKI and kubeconfigs; return the initial state."""
    state_dir.mkdir(parents=True)
    state_dir.chmod(0o700)
    ports = dict(PORTS)
    server = _url("https", ports["kube-apiserver"])
    pki.create_pki(state_dir / "pki", SERVICE_IP, node.NODE_IP)
    (state_dir / AUDIT_POLICY).write_text(AUDIT_POLICY_TEXT)
    pki.write_kubeconfig(state_dir / "kubeconfig", server, state_dir / "pki", pki.ADMIN)
    for identity in (pki.CONTROLLER_MANAGER, pki.SCHEDULER):
        pki.write_kubeconfig(
            state_dir / f"{identity.name}.kubeconfig", server, state_dir / "pki", identity
        )
    paths = node.NodePaths.of(state_dir)
    node.write_configs(paths, state_dir, state_dir / "pki" / "ca.crt")
    pki.write_kubeconfig(paths.kubelet_kubeconfig, server, state_dir / "pki", pki.KUBELET)
    state: dict[str, Any] = {
        "bin_dir": str(bin_dir),
        "server": server,
        "ports": ports,
        "components": {},
    }
    _save_state(state_dir, state)
    return state


# --- nodes -------------------------------------------------------------------


def _node_manifest(worker: WorkerNode) -> dict[str, Any]:
    resources = {"cpu": worker.cpu, "memory": worker.memory, "pods": worker.pods}
    return {
        "apiVersion": "v1",
        "kind": "Node",
        "metadata": {
            "name": worker.name,
            "annotations": {KWOK_NODE_ANNOTATION: "fake"},
            "labels": {
                "type": "kwok",
                ROLE_LABEL: worker.role,
                "kubernetes.io/hostname": worker.name,
                "kubernetes.io/os": "linux",
                "kubernetes.io/arch": "amd64",
            },
        },
        "status": {"allocatable": resources, "capacity": resources},
    }


def _create_nodes(state_dir: Path, server: str) -> None:
    for worker in WORKER_NODES:
        status, body = _api(state_dir, server, "/api/v1/nodes", "POST", _node_manifest(worker))
        if status not in (201, 409):
            raise ClusterError(f"creating node {worker.name} failed: HTTP {status}: {body[:300]}")


REAL_NODE_TAINTS = [
    {"key": node.NODE_LABEL, "value": node.NODE_LABEL_VALUE, "effect": "NoSchedule"}
]


def _nodes_ready(state_dir: Path, server: str) -> bool:
    """Every node reports Ready=True; the kwok nodes carry no taint, the real one only its own."""
    status, body = _api(state_dir, server, "/api/v1/nodes")
    if status != 200:
        return False
    nodes = {item["metadata"]["name"]: item for item in json.loads(body)["items"]}
    expected: dict[str, list[dict[str, str]]] = {worker.name: [] for worker in WORKER_NODES}
    expected[node.NODE_NAME] = REAL_NODE_TAINTS
    for name, taints in expected.items():
        found = nodes.get(name)
        if found is None:
            return False
        conditions = found.get("status", {}).get("conditions", [])
        ready = any(c["type"] == "Ready" and c["status"] == "True" for c in conditions)
        present = [
            {key: taint[key] for key in ("key", "value", "effect") if key in taint}
            for taint in found.get("spec", {}).get("taints", [])
        ]
        if not ready or present != taints:
            return False
    return True


# --- images on the real node ---------------------------------------------------


def image_present(state_dir: Path, reference: str) -> bool:
    """True when the node's containerd holds ``reference`` (``docker.io/library/...`` form)."""
    listed = _ctr(state_dir, "images", "list", "--quiet", timeout=30)
    return listed.returncode == 0 and reference in listed.stdout.split()


def import_image(state_dir: Path, image_archive: Path) -> None:
    """Import a ``docker save``/OCI archive into the node's containerd (unpacked, for the CRI)."""
    result = _ctr(state_dir, "images", "import", "--no-unpack=false", str(image_archive))
    if result.returncode != 0:
        result = _ctr(state_dir, "images", "import", str(image_archive))
    if result.returncode != 0:
        raise ClusterError(f"ctr images import {image_archive} failed: {result.stderr.strip()}")


def _import_sandbox_image(state_dir: Path, bin_dir: Path) -> None:
    """Pack build.sh's static ``pause`` into a one-file image and import it as the sandbox."""
    target = node.NodePaths.of(state_dir).images / "pause.tar"
    archive.write_single_binary_image(
        target, node.SANDBOX_IMAGE, {"/pause": bin_dir / "pause"}, ["/pause"]
    )
    import_image(state_dir, target)


# --- public API ----------------------------------------------------------------


def _info(state_dir: Path, state: dict[str, Any], started: bool) -> ClusterInfo:
    return ClusterInfo(
        state_dir=state_dir,
        kubeconfig=state_dir / "kubeconfig",
        bin_dir=Path(state["bin_dir"]),
        server=state["server"],
        ports=dict(state["ports"]),
        pids={name: entry["pid"] for name, entry in state["components"].items()},
        started=started,
        holder=state.get("holder", 0),
    )


def _holder(state: dict[str, Any] | None) -> netns.Namespaces | None:
    """The cluster's namespaces, or None when its holder process is gone."""
    if state is None or not state.get("holder"):
        return None
    if not _is_our_process(state["holder"], netns.HOLDER_BINARY):
        return None
    return netns.Namespaces(state["holder"])


def _join(state: dict[str, Any] | None) -> bool:
    """Join the cluster's network namespace when it still exists; True when joined."""
    namespaces = _holder(state)
    if namespaces is None:
        return False
    if not netns.in_network(namespaces):
        netns.join_network(namespaces)
    return True


def _all_alive(state: dict[str, Any]) -> bool:
    components = state.get("components", {})
    return set(components) == set(COMPONENTS) and all(
        _is_our_process(entry["pid"], entry["binary"]) for entry in components.values()
    )


def _healthy(state_dir: Path, state: dict[str, Any] | None) -> bool:
    return (
        state is not None
        and _join(state)
        and _all_alive(state)
        and _api(state_dir, state["server"], "/readyz") == (200, "ok")
    )


def _start_component(name: str, state_dir: Path, state: dict[str, Any], clock: _Clock) -> None:
    binary = SYSTEM_BINARIES.get(name) or str(Path(state["bin_dir"]) / name)
    argv = [binary, *ARGS[name](state_dir, state["ports"])]
    home = state_dir / "kwok-home" if name == "kwok" else None
    if home is not None:
        home.mkdir(exist_ok=True)
    log = state_dir / "logs" / f"{name}.log"
    where = "unix socket" if name == "containerd" else f"port {state['ports'].get(name, 2379)}"
    clock.say(f"starting {name} ({where})")
    enter = netns.Namespaces(state["holder"]).enter_all() if name in IN_MOUNT_NAMESPACE else None
    group = cpu_weights.apply(_cpu_group(state_dir, cpu_weights.COMPONENT_ROLES[name]))
    pid = _spawn(argv, log, _child_env(home), cpu_weights.chain(cpu_weights.joiner(group), enter))
    state["components"][name] = {"pid": pid, "binary": binary, "log": str(log)}
    _save_state(state_dir, state)
    try:
        _wait_until(
            _health_check(name, state_dir, state["ports"]), 180, f"{name} health", [(pid, binary)]
        )
    except ClusterError as err:
        raise ClusterError(f"{err}; excerpt of {log}:\n{_log_excerpt(log)}") from err
    clock.say(f"{name} is healthy (pid {pid})")


def _default_service_account_exists(state_dir: Path, server: str) -> bool:
    path = "/api/v1/namespaces/default/serviceaccounts/default"
    return _api(state_dir, server, path)[0] == 200


def _create_namespaces(state_dir: Path, state: dict[str, Any], clock: _Clock) -> None:
    """Start the holder, give ``lo`` the node and Service addresses, and join the network."""
    tmpfs = (node.CONTAINERD_SHIM_DIR,)
    state["created_mount_points"] = netns.missing_mount_points(tmpfs)
    namespaces = netns.create_holder(state_dir / "logs" / "holder.log")
    state["holder"] = namespaces.holder
    _save_state(state_dir, state)
    netns.set_up(namespaces, (node.NODE_IP, SERVICE_IP), tmpfs)
    netns.join_network(namespaces)
    clock.say(
        f"private network namespace (holder pid {namespaces.holder}): lo with 127.0.0.1, "
        f"{node.NODE_IP} (node), {SERVICE_IP} (kubernetes Service)"
    )


CLUSTER_ROLES = ("pods", "node", "control")
"""The cgroups of the cluster itself (`cpu_weights`); ``robots`` belongs to the experiment."""


def _cpu_group(state_dir: Path, role: str) -> cpu_weights.CpuGroup:
    """``role``'s cgroup and weight for this process's nice value."""
    return cpu_weights.group(state_dir, role, os.nice(0))


def _apply_cpu_weights(state_dir: Path, clock: _Clock) -> None:
    """Create the cluster's cgroups and set their weights for the caller's nice value."""
    groups = [_cpu_group(state_dir, role) for role in CLUSTER_ROLES]
    applied = [g for g in groups if cpu_weights.apply(g) is not None]
    if applied:
        clock.say(f"CPU weights (cpu.shares, nice {os.nice(0)}): {cpu_weights.describe(applied)}")
    else:
        clock.say("no cgroup CPU controller on this host: the cluster's parts are not weighted")


def _start_cluster(state_dir: Path, state: dict[str, Any], clock: _Clock) -> None:
    _create_namespaces(state_dir, state, clock)
    node.create_cgroup_root(state_dir)
    _apply_cpu_weights(state_dir, clock)
    for name in COMPONENTS[:5]:
        _start_component(name, state_dir, state, clock)
    server = state["server"]
    watch = [(entry["pid"], entry["binary"]) for entry in state["components"].values()]
    _wait_until(
        lambda: _default_service_account_exists(state_dir, server),
        120,
        "the default ServiceAccount",
        watch,
    )
    clock.say("default ServiceAccount exists; registering fake worker nodes")
    _create_nodes(state_dir, server)
    _start_component("containerd", state_dir, state, clock)
    _import_sandbox_image(state_dir, Path(state["bin_dir"]))
    clock.say(f"sandbox image {node.SANDBOX_IMAGE} imported")
    _start_component("kubelet", state_dir, state, clock)
    watch = [(entry["pid"], entry["binary"]) for entry in state["components"].values()]
    _wait_until(lambda: _nodes_ready(state_dir, server), 180, "worker nodes Ready", watch)
    clock.say(f"worker nodes are Ready (kwok: {len(WORKER_NODES)}, real: {node.NODE_NAME})")


def up(state_dir: Path | None = None, *, progress: Progress = print) -> ClusterInfo:
    """Start the local cluster, or return the running one if it is healthy.

    Builds missing binaries first (showing build.sh's progress). Returns once
    /readyz is ok, the default ServiceAccount exists and every node (the real
    one included) is Ready, with the calling process inside the cluster's network
    namespace. A stale or half-dead cluster in ``state_dir`` is torn down first.
    On failure the processes are stopped but the state dir (with logs) is kept.
    """
    state_dir = _resolve(state_dir)
    clock = _Clock(progress)
    with _locked(state_dir):
        state = _load_state(state_dir)
        if _healthy(state_dir, state):
            assert state is not None
            clock.say(f"already running: {state['server']}")
            _apply_cpu_weights(state_dir, clock)
            return _info(state_dir, state, started=False)
        if state_dir.exists():
            clock.say(f"removing stale cluster state in {state_dir}")
            _teardown(state_dir)
        check_host()
        bin_dir = build_binaries(progress)
        state = _prepare(state_dir, bin_dir)
        try:
            _start_cluster(state_dir, state, clock)
        except BaseException:
            _stop_all(state_dir, state)
            raise
        clock.say(f"cluster is up: {state['server']} (KUBECONFIG={state_dir / 'kubeconfig'})")
        return _info(state_dir, state, started=True)


def _stop_all(state_dir: Path, state: dict[str, Any]) -> None:
    """Stop the components in reverse start order, then everything left in the namespace.

    What is left: containerd's shims and the containers (they outlive containerd by
    design). Then the pods' cgroups go, and the holder, which takes the namespaces and
    every mount in them along.
    """
    for name in reversed(list(state.get("components", {}))):
        entry = state["components"][name]
        _stop_process(entry["pid"], entry["binary"])
    namespaces = _holder(state)
    if namespaces is not None:
        _kill_all(namespaces)
    node.remove_cgroup_root(state_dir)
    for role in CLUSTER_ROLES[1:]:
        cpu_weights.remove(_cpu_group(state_dir, role))
    if namespaces is not None:
        if netns.in_network(namespaces):
            netns.leave_network()
        _stop_process(namespaces.holder, netns.HOLDER_BINARY)
    netns.remove_mount_points(state.get("created_mount_points", []))


def _kill_all(namespaces: netns.Namespaces, timeout: float = 15.0) -> None:
    """SIGKILL every process in the network namespace but the holder; wait until gone."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        left = [
            pid
            for pid in netns.processes_in(namespaces)
            if pid != namespaces.holder and _proc_state(pid) not in (None, "Z", "X")
        ]
        if not left:
            return
        for pid in left:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
            _reap(pid)
        time.sleep(POLL_SECONDS)


def _teardown(state_dir: Path) -> None:
    state = _load_state(state_dir)
    if state is not None:
        _stop_all(state_dir, state)
    shutil.rmtree(state_dir, ignore_errors=True)


def down(state_dir: Path | None = None, *, progress: Progress = print) -> None:
    """Stop every process ``up`` started and everything left in its namespaces; remove state."""
    state_dir = _resolve(state_dir)
    with _locked(state_dir):
        if not state_dir.exists():
            progress(f"[cluster] nothing to stop in {state_dir}")
            return
        _teardown(state_dir)
        progress(f"[cluster] stopped and removed {state_dir}")


def status(state_dir: Path | None = None) -> dict[str, Any]:
    """Each component's pid/alive/log, and whether the apiserver answers /readyz."""
    state_dir = _resolve(state_dir)
    state = _load_state(state_dir)
    if state is None:
        return {"state_dir": str(state_dir), "running": False, "components": {}}
    components = {
        name: {
            "pid": entry["pid"],
            "alive": _is_our_process(entry["pid"], entry["binary"]),
            "log": entry["log"],
        }
        for name, entry in state["components"].items()
    }
    ready = _join(state) and _api(state_dir, state["server"], "/readyz") == (200, "ok")
    alive = set(components) == set(COMPONENTS) and all(c["alive"] for c in components.values())
    return {
        "state_dir": str(state_dir),
        "running": alive and ready,
        "server": state["server"],
        "kubeconfig": str(state_dir / "kubeconfig"),
        "bin_dir": state["bin_dir"],
        "ports": state["ports"],
        "holder": state.get("holder"),
        "node": node.NODE_NAME,
        "apiserver_ready": ready,
        "components": components,
    }


def _running_state(state_dir: Path) -> dict[str, Any]:
    state = _load_state(state_dir)
    if state is None or _holder(state) is None:
        raise ClusterError(f"no running local cluster in {state_dir}; run `fleet cluster up` first")
    return state


def env(state_dir: Path | None = None) -> str:
    """Shell lines that point kubectl and helm (put first on PATH) at the local cluster.

    The apiserver is reachable only inside the cluster's network namespace: the lines
    say so, and ``fleet cluster exec -- CMD`` (or ``exec -- bash``) runs a command there.
    """
    state_dir = _resolve(state_dir)
    state = _running_state(state_dir)
    kubeconfig = shlex.quote(str(state_dir / "kubeconfig"))
    bin_dir = shlex.quote(state["bin_dir"])
    return (
        f"export KUBECONFIG={kubeconfig}\n"
        f'export PATH={bin_dir}:"$PATH"\n'
        "# The cluster lives in its own network namespace: run kubectl and helm there with\n"
        "#   fleet cluster exec -- kubectl get nodes      (or: fleet cluster exec -- bash)\n"
        f"# or nsenter --target {state['holder']} --net -- kubectl get nodes\n"
    )


def exec_in(argv: list[str], state_dir: Path | None = None) -> None:
    """Replace this process with ``argv`` inside the cluster's network namespace.

    KUBECONFIG and PATH point at the cluster's kubeconfig and binaries (kubectl, helm).
    """
    state_dir = _resolve(state_dir)
    state = _running_state(state_dir)
    _join(state)
    environment = {
        **os.environ,
        "KUBECONFIG": str(state_dir / "kubeconfig"),
        "PATH": f"{state['bin_dir']}:{os.environ.get('PATH', '')}",
    }
    os.execvpe(argv[0], argv, environment)


def ensure_image(
    image_archive: Path, reference: str, marker: str, state_dir: Path | None = None
) -> bool | None:
    """Import ``image_archive`` into the running cluster's node unless this build is there.

    ``marker`` is a second name the import tags the image with (one per build), so a node
    holding an older build of ``reference`` gets the new one. A build already there is made
    ``reference`` again (another build may have taken the name since: without this an A/B
    run of two builds ran the later one twice). Returns True when imported, False when it was
    already there, None when no cluster runs.
    """
    state_dir = _resolve(state_dir)
    state = _load_state(state_dir)
    if not _join(state):
        return None
    if image_present(state_dir, marker):
        again = _ctr(state_dir, "images", "tag", "--force", marker, reference, timeout=60)
        if again.returncode != 0:
            raise ClusterError(
                f"ctr images tag {marker} {reference} failed: {again.stderr.strip()}"
            )
        return False
    import_image(state_dir, image_archive)
    tagged = _ctr(state_dir, "images", "tag", "--force", reference, marker, timeout=60)
    if tagged.returncode != 0:
        raise ClusterError(f"ctr images tag {reference} {marker} failed: {tagged.stderr.strip()}")
    return True

"""The local cluster's private namespaces: one network namespace, one mount namespace.

A *holder* process (``sleep infinity``, started with ``unshare(CLONE_NEWNET | CLONE_NEWNS)``)
keeps both namespaces alive while the cluster runs. The network namespace has only
loopback: 127.0.0.1, the node's address and the ``kubernetes`` Service address, all on
``lo``, so nothing the cluster binds is reachable from the host or from anyone else's
cluster, and fixed well-known ports never collide. The mount namespace (private
propagation) holds what containerd and the kubelet mount: overlay snapshots, pod volumes
and tmpfs over the paths containerd 1.6 hard-codes (``/run/containerd``); it disappears
with its last process, so no mount outlives the cluster.

Every process of the cluster joins the network namespace; containerd and the kubelet
(and through them every container) also join the mount namespace. A client process
(``fleet cluster exec``, the test session) joins the network namespace with
:func:`join_network`.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import subprocess
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

CLONE_NEWNS = 0x00020000
CLONE_NEWNET = 0x40000000
MS_REC = 0x4000
MS_PRIVATE = 1 << 18

HOLDER_BINARY = "/bin/sleep"

_libc = ctypes.CDLL(None, use_errno=True)


class NamespaceError(RuntimeError):
    """A namespace could not be created, entered or set up."""


def _check(result: int, what: str) -> None:
    if result != 0:
        errno = ctypes.get_errno()
        raise NamespaceError(f"{what} failed: {os.strerror(errno)} (errno {errno})")


def _unshare_private() -> None:
    """In the holder child before exec: new network + mount namespaces, mounts private."""
    _check(_libc.unshare(CLONE_NEWNET | CLONE_NEWNS), "unshare(CLONE_NEWNET|CLONE_NEWNS)")
    _check(_libc.mount(b"none", b"/", None, MS_REC | MS_PRIVATE, None), "mount --make-rprivate /")


def _setns(path: str, kind: int) -> None:
    fd = os.open(path, os.O_RDONLY | os.O_CLOEXEC)
    try:
        _check(_libc.setns(fd, kind), f"setns({path})")
    finally:
        os.close(fd)


@dataclass(frozen=True)
class Namespaces:
    """The holder's pid: its /proc entries name the two namespaces."""

    holder: int

    @property
    def net(self) -> str:
        return f"/proc/{self.holder}/ns/net"

    @property
    def mnt(self) -> str:
        return f"/proc/{self.holder}/ns/mnt"

    def net_inode(self) -> int | None:
        """The network namespace's inode, or None once the holder is gone."""
        try:
            return os.stat(self.net).st_ino
        except OSError:
            return None

    def enter_all(self) -> Callable[[], None]:
        """A ``preexec_fn`` that moves a child into both namespaces before it execs."""
        net, mnt = self.net, self.mnt

        def enter() -> None:
            _setns(net, CLONE_NEWNET)
            _setns(mnt, CLONE_NEWNS)

        return enter

    def run(self, argv: list[str], mount: bool = False) -> subprocess.CompletedProcess[str]:
        """Run a short command inside the network (and optionally mount) namespace."""
        flags = ["--net"] + (["--mount"] if mount else [])
        return subprocess.run(
            ["nsenter", f"--target={self.holder}", *flags, "--", *argv],
            capture_output=True,
            text=True,
            check=False,
            timeout=60,
        )


def create_holder(log: Path) -> Namespaces:
    """Start the holder in new network and mount namespaces; return it (not set up yet)."""
    log.parent.mkdir(parents=True, exist_ok=True)
    with open(log, "ab") as out:
        proc = subprocess.Popen(
            [HOLDER_BINARY, "infinity"],
            stdin=subprocess.DEVNULL,
            stdout=out,
            stderr=subprocess.STDOUT,
            start_new_session=True,
            preexec_fn=_unshare_private,
        )
    return Namespaces(proc.pid)


def set_up(namespaces: Namespaces, addresses: tuple[str, ...], tmpfs: tuple[Path, ...]) -> None:
    """Bring ``lo`` up with the extra /32 ``addresses``; mount a tmpfs on each ``tmpfs`` path.

    The tmpfs mount points are created on the host filesystem when missing (an empty
    directory; :func:`remove_mount_points` takes it away again).
    """
    script = ["set -e", "ip link set lo up"]
    script += [f"ip addr add {address}/32 dev lo" for address in addresses]
    for path in tmpfs:
        script += [f"mkdir -p {path}", f"mount -t tmpfs -o mode=0711 cnmpc-fleet {path}"]
    result = namespaces.run(["sh", "-c", "\n".join(script)], mount=True)
    if result.returncode != 0:
        raise NamespaceError(f"setting up the cluster namespaces failed: {result.stderr.strip()}")


def missing_mount_points(paths: tuple[Path, ...]) -> list[str]:
    """The tmpfs mount points that do not exist yet (to remove after the cluster is gone)."""
    return [str(path) for path in paths if not path.exists()]


def remove_mount_points(paths: list[str]) -> None:
    """Remove mount points this cluster created, if empty (another cluster's stay: EBUSY)."""
    for path in paths:
        with contextlib.suppress(OSError):
            os.rmdir(path)


_original_net: int | None = None


def join_network(namespaces: Namespaces) -> None:
    """Move the calling thread (and every process it starts later) into the network namespace.

    The first join remembers the namespace the process came from, for :func:`leave_network`.
    """
    global _original_net
    if _original_net is None:
        _original_net = os.open("/proc/thread-self/ns/net", os.O_RDONLY | os.O_CLOEXEC)
    _setns(namespaces.net, CLONE_NEWNET)


def leave_network() -> None:
    """Return the calling thread to the network namespace it had before :func:`join_network`."""
    global _original_net
    if _original_net is None:
        return
    _check(_libc.setns(_original_net, CLONE_NEWNET), "setns(original network namespace)")
    os.close(_original_net)
    _original_net = None


def in_network(namespaces: Namespaces) -> bool:
    """True when the calling thread is inside the namespaces' network namespace."""
    inode = namespaces.net_inode()
    return inode is not None and os.stat("/proc/thread-self/ns/net").st_ino == inode


def processes_in(namespaces: Namespaces) -> list[int]:
    """Every process in the network namespace, except this one and its ancestors.

    Every process there was started by the cluster (containerd shims and host-network
    containers included), so ``down`` may stop them all; a client that joined the
    namespace (this process, or a shell that runs ``fleet cluster down``) is spared.
    """
    inode = namespaces.net_inode()
    if inode is None:
        return []
    spared = _ancestors(os.getpid())
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) in spared:
            continue
        try:
            if (entry / "ns" / "net").stat().st_ino == inode:
                found.append(int(entry.name))
        except OSError:
            continue
    return found


def _ancestors(pid: int) -> set[int]:
    chain = set()
    while pid > 1:
        chain.add(pid)
        try:
            stat = Path(f"/proc/{pid}/stat").read_text()
        except OSError:
            break
        pid = int(stat.rsplit(")", 1)[1].split()[1])
    return chain

"""CPU weights of the local cluster's parts: the guarantees a real deployment has, on one machine.

On a real deployment the CNMPC pods run on worker nodes of their own, the robots are separate
hardware, and the control plane runs on other machines. Here all of them share one host, and
on cgroup v1 every process the cluster starts would sit in the host's root ``cpu`` cgroup.
There each *thread* competes with its own nice weight (1024 at nice 0), while a child cgroup
competes as *one* entity with the weight ``cpu.shares``, split over the CPUs it runs on. The
kubelet gives its top cgroup's ``kubepods`` the node's allocatable CPU (2048 on 2 cores), but
the top cgroup itself (``cgroupRoot``, made by `node.create_cgroup_root`) had the default 1024:
the whole pod tree counted as one nice-0 thread against etcd, the apiserver, the
controller-manager, kwok, containerd, the kubelet, the simulator and the link emulator (each
thread a full nice-0 weight). Measured in the full experiment at 03:05 UTC: the controllers
got about their *requests* (0.22-0.34 cores) of 0.62-0.74 limits, and their solve p95 was
0.7-1.3 x Ts from waiting for a core, whatever the pods' requests and limits said.

So each part gets a cgroup of its own in the ``cpu`` hierarchy, siblings under the root:

* ``pods`` (the kubelet's ``cgroupRoot``, :func:`local_cluster.node.cgroup_root`): the node's
  pods, weight :data:`PODS_SHARES`. Their CFS quotas (the limits) still cap each pod; inside,
  the kubelet splits the weight by the pods' requests as on any node.
* ``robots``: the simulator and the link emulator (``fleet experiment --cluster``), weight
  :data:`ROBOTS_SHARES`, the highest: real hardware does not wait for the cloud's CPU.
* ``node``: containerd (and its shims) and the kubelet, the node's own agents (a real node's
  system/kube-reserved), weight :data:`NODE_SHARES`.
* ``control``: etcd, the apiserver, the controller-manager, the scheduler and kwok, weight
  :data:`CONTROL_SHARES`: on other machines in reality; here it mostly runs on what the
  others leave, but keeps enough to answer (a change needs it, a control cycle does not).

The weights are scaled by the nice value of the process that makes the cluster
(:func:`scaled_shares`, the kernel's own nice-to-weight table): a cluster started under
``nice -n 19`` (a test run on a shared machine) stays background work as a whole, and one
started at nice 0 (a heavy measurement) gets the guarantee. The pods alone never drop below
:data:`PODS_FLOOR`, the weight their cgroup had before (so a nice-19 test run's pods are no
worse off than they were). CPU time is work-conserving: a
weight only matters while the CPU is contended, and an idle part's share goes to the others.

cgroup v2 (``cpu.weight``, 1-10000) is handled by the same scaling (:func:`v2_weight`) but
was not measured: this project's machine is cgroup v1.
"""

from __future__ import annotations

import contextlib
import os
import signal
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from local_cluster import node

CGROUP_MOUNT = Path("/sys/fs/cgroup")
NICE_0_WEIGHT = 1024
SHARES_MIN, SHARES_MAX = 2, 262144
"""The kernel's bounds of cgroup v1 ``cpu.shares``."""

PODS_SHARES = 32768
"""32 nice-0 threads' worth (16 per CPU on 2 cores): the pods win a contended core against any
plausible number of busy host threads; their CFS quotas still cap each of them."""
ROBOTS_SHARES = 65536
"""64 nice-0 threads' worth, above the pods: robots (and the link) are hardware of their own,
which the cloud's load never slows. Their demand is small and fixed (the sim steps a given
swarm at a given rate: 0.15 cores measured for 4 agents, sim and emulator), so it costs the
pods little."""
NODE_SHARES = 4096
"""Four nice-0 threads' worth for containerd and the kubelet together."""
CONTROL_SHARES = 4096
"""Four nice-0 threads' worth for the whole control plane while the CPU is contended: about
what its busy threads weighed in the root cgroup before, at the same nice value (a quarter
of one thread, tried first, let the apiserver time out under ``nice -n 19`` at load 22)."""
PODS_FLOOR = 1024
"""The pods never weigh less than the kubelet's root did before (a new cgroup's default)."""

ROLES = {
    "pods": PODS_SHARES,
    "robots": ROBOTS_SHARES,
    "node": NODE_SHARES,
    "control": CONTROL_SHARES,
}
"""Each part's cgroup v1 ``cpu.shares`` at nice 0."""

COMPONENT_ROLES = {
    "etcd": "control",
    "kube-apiserver": "control",
    "kube-controller-manager": "control",
    "kube-scheduler": "control",
    "kwok": "control",
    "containerd": "node",
    "kubelet": "node",
}
"""The cgroup of each process `fleet cluster up` starts."""

NICE_WEIGHTS = (
    88761, 71755, 56483, 46273, 36291, 29154, 23254, 18705, 14949, 11916,
    9548, 7620, 6100, 4904, 3906, 3121, 2501, 1991, 1586, 1277,
    1024, 820, 655, 526, 423, 335, 272, 215, 172, 137,
    110, 87, 70, 56, 45, 36, 29, 23, 18, 15,
)  # fmt: skip
"""The kernel's ``sched_prio_to_weight``: the CFS weight of nice -20 ... 19."""


@dataclass(frozen=True)
class CpuGroup:
    """One part's cgroup in the ``cpu`` hierarchy and the weight it gets."""

    role: str
    name: str
    """the cgroup's path below the hierarchy's mount, with a leading ``/``"""
    shares: int
    """cgroup v1 ``cpu.shares`` (already scaled by the caller's nice)"""


def nice_weight(nice: int) -> int:
    """The CFS weight of a thread at ``nice`` (clamped to -20..19)."""
    return NICE_WEIGHTS[min(max(nice, -20), 19) + 20]


def scaled_shares(shares: int, nice: int, floor: int = SHARES_MIN) -> int:
    """``shares`` as meant at nice 0, scaled to ``nice``: the part keeps its caller's priority
    against the rest of the machine (nice 19: 15/1024 of it), never below ``floor``."""
    scaled = round(shares * nice_weight(nice) / NICE_0_WEIGHT)
    return min(max(scaled, floor, SHARES_MIN), SHARES_MAX)


def v2_weight(shares: int) -> int:
    """cgroup v2 ``cpu.weight`` for v1 ``shares`` (1024 -> 100, the defaults of each)."""
    return min(max(round(shares * 100 / NICE_0_WEIGHT), 1), 10000)


def group_name(state_dir: Path, role: str) -> str:
    """The cgroup of ``role`` for the cluster in ``state_dir`` (``pods``: the kubelet's root)."""
    if role not in ROLES:
        raise ValueError(f"unknown CPU role {role!r} (one of {', '.join(ROLES)})")
    pods = node.cgroup_root(state_dir)
    return pods if role == "pods" else f"{pods}-{role}"


def group(state_dir: Path, role: str, nice: int) -> CpuGroup:
    """The cgroup and weight of ``role`` for a caller at ``nice`` (pure)."""
    floor = PODS_FLOOR if role == "pods" else SHARES_MIN
    return CpuGroup(role, group_name(state_dir, role), scaled_shares(ROLES[role], nice, floor))


def cpu_hierarchy(mount: Path = CGROUP_MOUNT) -> Path | None:
    """The mount of the ``cpu`` controller: v1's ``cpu`` hierarchy, or the v2 root; None
    when neither offers CPU weights."""
    if (mount / "cgroup.controllers").exists():
        controllers = (mount / "cgroup.controllers").read_text().split()
        return mount if "cpu" in controllers else None
    v1 = mount / "cpu"
    return v1.resolve() if (v1 / "cpu.shares").exists() else None


def apply(cpu_group: CpuGroup, mount: Path = CGROUP_MOUNT) -> Path | None:
    """Create the group's cgroup (if missing) and set its weight; return its directory.

    None when this host has no CPU controller to weigh with (nothing is changed then).
    """
    hierarchy = cpu_hierarchy(mount)
    if hierarchy is None:
        return None
    path = hierarchy / cpu_group.name.lstrip("/")
    path.mkdir(exist_ok=True)
    if (path / "cpu.shares").exists():
        (path / "cpu.shares").write_text(str(cpu_group.shares))
    elif (path / "cpu.weight").exists():
        (path / "cpu.weight").write_text(str(v2_weight(cpu_group.shares)))
    return path


def shares_of(cpu_group: CpuGroup, mount: Path = CGROUP_MOUNT) -> int | None:
    """The weight the kernel holds for the group now (v1 shares), None if it does not exist."""
    hierarchy = cpu_hierarchy(mount)
    path = None if hierarchy is None else hierarchy / cpu_group.name.lstrip("/") / "cpu.shares"
    if path is None or not path.exists():
        return None
    return int(path.read_text())


def joiner(directory: Path | None) -> Callable[[], None] | None:
    """A ``preexec_fn`` that moves the new process into the cgroup ``directory`` (None: none).

    The child moves itself before it execs, so whatever it forks later (containerd's shims,
    ``ip netns exec``'s program) starts inside the group.
    """
    if directory is None:
        return None
    procs = str(directory / "cgroup.procs")

    def join() -> None:
        with open(procs, "w") as out:
            out.write(str(os.getpid()))

    return join


def chain(*steps: Callable[[], None] | None) -> Callable[[], None] | None:
    """One ``preexec_fn`` running each given step in order (None when there is none)."""
    given = [step for step in steps if step is not None]
    if not given:
        return None

    def run() -> None:
        for step in given:
            step()

    return run


def processes(directory: Path) -> set[int]:
    """Every process in the cgroup ``directory`` and below."""
    pids: set[int] = set()
    for procs in directory.rglob("cgroup.procs"):
        with contextlib.suppress(OSError):
            pids.update(int(line) for line in procs.read_text().split())
    return pids


def remove(cpu_group: CpuGroup, timeout: float = 10.0, mount: Path = CGROUP_MOUNT) -> bool:
    """Kill what is left in the group (only this cluster's processes are there), then remove
    it. True when it is gone (or never existed)."""
    hierarchy = cpu_hierarchy(mount)
    if hierarchy is None:
        return True
    path = hierarchy / cpu_group.name.lstrip("/")
    deadline = time.monotonic() + timeout
    while path.exists():
        for pid in processes(path):
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        for child in sorted((p for p in path.rglob("*") if p.is_dir()), reverse=True):
            with contextlib.suppress(OSError):
                child.rmdir()
        with contextlib.suppress(OSError):
            path.rmdir()
        if not path.exists():
            return True
        if time.monotonic() > deadline:
            return False
        time.sleep(0.1)
    return True


def describe(groups: list[CpuGroup]) -> str:
    """One line for the progress output: each part's weight."""
    return ", ".join(f"{g.role} {g.shares}" for g in groups)

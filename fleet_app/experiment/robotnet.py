"""The robots' network: a private network namespace for the swarm, a veth pair to the cluster.

The swarm runs outside the cluster, as in the paper: in its own network namespace, joined to
the cluster's namespace by one veth pair with addresses from a private /30 that exist only in
those two namespaces (no route anywhere else, nothing on the host's interfaces). Every IPv4
packet crossing the robots' end of the veth passes the link emulator (`emulator.py`):
leaving it is the uplink, arriving the downlink.

Root is needed (``ip netns``, ``iptables``). `RobotNetwork.down` stops what `up` started and
deletes the robots' namespace, which removes the veth pair and the iptables rules with it;
`leftovers` says what would remain (nothing, after a clean `down`).

The cluster's namespace is a named one (``/run/netns/NAME``) or the caller's own; one with a
default route (the host's) is refused, so the veth never lands on the host.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fleet_app.experiment.emulator import DOWNLINK_QUEUE, UPLINK_QUEUE
from fleet_app.experiment.link import LinkProfile
from local_cluster.cpu_weights import joiner

NETNS_DIR = Path("/run/netns")


class RobotNetworkError(RuntimeError):
    """The robots' network could not be made (the message says which step and why)."""


@dataclass(frozen=True)
class RobotNetConfig:
    """Names and addresses of the robots' network."""

    name: str = "fleet-robots"
    """the robots' network namespace (``/run/netns/<name>``)"""
    cluster_netns: str | None = None
    """the cluster's namespace: a name under /run/netns, a path (``/proc/PID/ns/net`` of a
    process in it, as the local cluster's namespace holder), or None: the caller's own"""
    cluster_address: str = "10.77.0.1"
    robot_address: str = "10.77.0.2"
    prefix: int = 30
    profile: LinkProfile = field(default_factory=LinkProfile)
    cpu_group: Path | None = None
    """a cgroup directory the emulator and every started process join (robots are separate
    hardware: `local_cluster.cpu_weights`), or None: the caller's own"""

    @property
    def robot_veth(self) -> str:
        """Return the robots' end of the veth (at most 15 characters)."""
        return f"{self.name[:12]}-r"

    @property
    def cluster_veth(self) -> str:
        """Return the cluster's end of the veth."""
        return f"{self.name[:12]}-c"

    def validate(self) -> None:
        """Raise RobotNetworkError for a name the kernel or ``ip`` would refuse."""
        if self.cluster_netns is not None and not netns_path(self.cluster_netns).exists():
            raise RobotNetworkError(f"the cluster's namespace {self.cluster_netns} does not exist")
        if not self.name or not all(c.isalnum() or c in "-_" for c in self.name):
            raise RobotNetworkError(f"namespace name {self.name!r}: use letters, digits, - or _")
        if self.cluster_netns == self.name:
            raise RobotNetworkError("the robots and the cluster need two namespaces")
        self.profile.validate()


def netns_path(name: str) -> Path:
    """Return the file of a namespace given by name (under /run/netns) or by path."""
    return Path(name) if name.startswith("/") else NETNS_DIR / name


def in_netns(name: str | None, argv: Sequence[str]) -> list[str]:
    """Return ``argv`` run inside the namespace (by name or path; None: the caller's own)."""
    if name is None:
        return list(argv)
    return ["nsenter", f"--net={netns_path(name)}", *argv]


def setup_commands(config: RobotNetConfig) -> list[list[str]]:
    """Return the commands that make the namespace, the veth and its addresses (pure)."""
    robot, cluster = config.name, config.cluster_netns
    robot_veth, cluster_veth = config.robot_veth, config.cluster_veth
    veth = ["ip", "link", "add", cluster_veth, "type", "veth"]
    cluster_cidr = _cidr(config.cluster_address, config)
    robot_cidr = _cidr(config.robot_address, config)
    return [
        ["ip", "netns", "add", robot],
        in_netns(robot, ["ip", "link", "set", "lo", "up"]),
        in_netns(cluster, [*veth, "peer", "name", robot_veth, "netns", robot]),
        in_netns(cluster, ["ip", "addr", "add", cluster_cidr, "dev", cluster_veth]),
        in_netns(robot, ["ip", "addr", "add", robot_cidr, "dev", robot_veth]),
        in_netns(cluster, ["ip", "link", "set", cluster_veth, "up"]),
        in_netns(robot, ["ip", "link", "set", robot_veth, "up"]),
    ]


def queue_rules(config: RobotNetConfig, iptables: str) -> list[list[str]]:
    """Return the iptables rules that send the robots' link through the emulator (pure)."""
    veth = config.robot_veth
    up = ["-A", "OUTPUT", "-o", veth, "-j", "NFQUEUE", "--queue-num", str(UPLINK_QUEUE)]
    down = ["-A", "INPUT", "-i", veth, "-j", "NFQUEUE", "--queue-num", str(DOWNLINK_QUEUE)]
    return [in_netns(config.name, [iptables, "-w", *rule]) for rule in (up, down)]


def _cidr(address: str, config: RobotNetConfig) -> str:
    return f"{address}/{config.prefix}"


def _run(argv: Sequence[str]) -> str:
    done = subprocess.run(list(argv), capture_output=True, text=True, check=False)
    if done.returncode:
        raise RobotNetworkError(f"{' '.join(argv)}: {done.stderr.strip() or done.returncode}")
    return done.stdout


def _iptables() -> str:
    for name in ("iptables-legacy", "iptables"):
        if shutil.which(name):
            return name
    raise RobotNetworkError("iptables not found (Debian: apt-get install iptables)")


class RobotNetwork:
    """The robots' namespace with its emulated link; a context manager (`up`, `down`)."""

    def __init__(self, config: RobotNetConfig) -> None:
        config.validate()
        self.config = config
        self.processes: list[subprocess.Popen[bytes]] = []
        self.emulator: subprocess.Popen[bytes] | None = None
        self.link_stats: dict[str, Any] = {}
        self._workdir = Path(tempfile.mkdtemp(prefix=f"{config.name}-"))

    def __enter__(self) -> RobotNetwork:
        self.up()
        return self

    def __exit__(self, *_: object) -> None:
        self.down()

    def up(self) -> None:
        """Make the namespace, the veth and the emulated link; undo all on a failure."""
        self._refuse_host_namespace()
        if (NETNS_DIR / self.config.name).exists():
            raise RobotNetworkError(
                f"namespace {self.config.name} exists already (`ip netns del` it if stale)"
            )
        try:
            for argv in setup_commands(self.config):
                _run(argv)
            self._start_emulator()
            for argv in queue_rules(self.config, _iptables()):
                _run(argv)
        except BaseException:
            self.down()
            raise

    def popen(self, argv: Sequence[str], **kwargs: Any) -> subprocess.Popen[bytes]:
        """Start a process inside the robots' namespace; `down` stops it if still running."""
        process = subprocess.Popen(
            in_netns(self.config.name, argv), preexec_fn=joiner(self.config.cpu_group), **kwargs
        )
        self.processes.append(process)
        return process

    def down(self) -> None:
        """Stop the started processes and delete the namespace (veth and rules go with it)."""
        for process in reversed(self.processes):
            _stop(process)
        if self.emulator is not None:
            _stop(self.emulator)
            stats = self._workdir / "stats.json"
            if stats.exists():
                self.link_stats = json.loads(stats.read_text(encoding="utf-8"))
            self.emulator = None
        if (NETNS_DIR / self.config.name).exists():
            _run(["ip", "netns", "del", self.config.name])
        deadline = time.monotonic() + 10.0
        while self.leftovers() and time.monotonic() < deadline:
            time.sleep(0.05)
        shutil.rmtree(self._workdir, ignore_errors=True)

    def leftovers(self) -> list[str]:
        """Return what of this network still exists (empty once it is down)."""
        found = []
        if (NETNS_DIR / self.config.name).exists():
            found.append(f"namespace {self.config.name}")
        links = subprocess.run(
            in_netns(self.config.cluster_netns, ["ip", "-o", "link", "show"]),
            capture_output=True,
            text=True,
            check=False,
        ).stdout
        if f" {self.config.cluster_veth}@" in links:
            found.append(f"veth {self.config.cluster_veth}")
        if self.emulator is not None and self.emulator.poll() is None:
            found.append(f"emulator pid {self.emulator.pid}")
        return found

    def _start_emulator(self) -> None:
        ready = self._workdir / "ready"
        argv = [sys.executable, "-m", "fleet_app.experiment.emulator"]
        argv += ["--profile", json.dumps(self.config.profile.as_dict())]
        argv += ["--ready", str(ready), "--stats", str(self._workdir / "stats.json")]
        log = (self._workdir / "emulator.log").open("wb")
        self.emulator = subprocess.Popen(
            in_netns(self.config.name, argv),
            stdout=log,
            stderr=subprocess.STDOUT,
            preexec_fn=joiner(self.config.cpu_group),
        )
        deadline = time.monotonic() + 20.0
        while not ready.exists():
            if self.emulator.poll() is not None or time.monotonic() > deadline:
                text = (self._workdir / "emulator.log").read_text(errors="replace")
                raise RobotNetworkError(f"the link emulator did not start: {text.strip()}")
            time.sleep(0.05)

    def _refuse_host_namespace(self) -> None:
        """Refuse a cluster side with a default route: that is the host's (or a routed) one."""
        routes = _run(in_netns(self.config.cluster_netns, ["ip", "route", "show", "default"]))
        if routes.strip():
            raise RobotNetworkError(
                "the cluster side's network namespace has a default route (the host's?); run "
                "inside a private one (`unshare -n`, or the cluster's) so nothing touches the host"
            )


def _stop(process: subprocess.Popen[bytes]) -> None:
    if process.poll() is None:
        process.terminate()
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()

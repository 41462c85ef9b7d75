"""The local cluster's CPU weights (local_cluster.cpu_weights): pure rules, and the cgroup
files they write, on a directory shaped like a cgroup v1 ``cpu`` hierarchy (no real cgroup)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from local_cluster import cpu_weights, node


def test_the_robots_then_the_pods_outweigh_the_node_and_the_control_plane() -> None:
    shares = cpu_weights.ROLES
    assert shares["robots"] > shares["pods"] > shares["node"] >= shares["control"]
    assert shares["pods"] >= 16 * cpu_weights.NICE_0_WEIGHT, "many busy root threads' worth"
    assert set(cpu_weights.COMPONENT_ROLES.values()) == {"node", "control"}


def test_weights_follow_the_callers_nice_value() -> None:
    assert cpu_weights.nice_weight(0) == 1024
    assert cpu_weights.nice_weight(19) == 15
    assert cpu_weights.nice_weight(-20) == 88761
    assert cpu_weights.nice_weight(40) == 15, "clamped like the kernel's range"
    assert cpu_weights.scaled_shares(32768, 0) == 32768
    assert cpu_weights.scaled_shares(32768, 19) == 480, "a nice-19 cluster stays background"
    assert cpu_weights.scaled_shares(4096, 19) == 60
    assert cpu_weights.scaled_shares(4096, 19, floor=1024) == 1024
    assert cpu_weights.scaled_shares(2, 19) == cpu_weights.SHARES_MIN
    assert cpu_weights.scaled_shares(262144, -20) == cpu_weights.SHARES_MAX
    assert cpu_weights.v2_weight(1024) == 100
    assert cpu_weights.v2_weight(262144) == 10000
    assert cpu_weights.v2_weight(2) == 1


def test_each_part_has_its_own_cgroup_beside_the_kubelets_root(tmp_path: Path) -> None:
    state = tmp_path / "state"
    pods = cpu_weights.group(state, "pods", 0)
    assert pods.name == node.cgroup_root(state) and pods.shares == cpu_weights.PODS_SHARES
    assert cpu_weights.group(state, "pods", 19).shares == 1024, "never below what it had"
    assert cpu_weights.group(state, "control", 19).shares == 60
    robots = cpu_weights.group(state, "robots", 10)
    assert robots.name == f"{node.cgroup_root(state)}-robots"
    assert robots.shares == round(cpu_weights.ROBOTS_SHARES * 110 / 1024)
    other = cpu_weights.group(tmp_path / "other", "robots", 10)
    assert other.name != robots.name, "two clusters on one host do not share a cgroup"
    with pytest.raises(ValueError, match="unknown CPU role 'sim'"):
        cpu_weights.group(state, "sim", 0)


def _v1_mount(tmp_path: Path) -> Path:
    """A directory with a v1 ``cpu`` hierarchy's root files; mkdir below it makes none."""
    mount = tmp_path / "cgroup"
    (mount / "cpu").mkdir(parents=True)
    (mount / "cpu" / "cpu.shares").write_text("1024\n")
    return mount


def test_apply_creates_the_group_and_writes_its_shares(tmp_path: Path) -> None:
    mount = _v1_mount(tmp_path)
    group = cpu_weights.group(tmp_path / "state", "control", 0)
    path = mount / "cpu" / group.name.lstrip("/")
    path.mkdir()
    (path / "cpu.shares").write_text("1024\n")  # what the kernel puts in a new cgroup
    assert cpu_weights.apply(group, mount) == path
    assert (path / "cpu.shares").read_text() == "4096"
    assert cpu_weights.shares_of(group, mount) == 4096
    absent = cpu_weights.group(tmp_path / "state", "robots", 0)
    assert cpu_weights.shares_of(absent, mount) is None


def test_no_cpu_controller_changes_nothing(tmp_path: Path) -> None:
    mount = tmp_path / "empty"
    mount.mkdir()
    group = cpu_weights.group(tmp_path / "state", "pods", 0)
    assert cpu_weights.cpu_hierarchy(mount) is None
    assert cpu_weights.apply(group, mount) is None
    assert list(mount.iterdir()) == []
    assert cpu_weights.remove(group, mount=mount)
    (mount / "cgroup.controllers").write_text("memory pids\n")  # v2 without cpu
    assert cpu_weights.cpu_hierarchy(mount) is None


def test_a_started_process_joins_the_group_before_it_runs(tmp_path: Path) -> None:
    """The preexec step writes the child's own pid to ``cgroup.procs``, then the other steps."""
    directory = tmp_path / "group"
    directory.mkdir()
    order = tmp_path / "order"
    join = cpu_weights.joiner(directory)
    assert cpu_weights.joiner(None) is None
    assert cpu_weights.chain(None, None) is None

    def after() -> None:
        with open(order, "w") as out:
            out.write((directory / "cgroup.procs").read_text())

    child = subprocess.Popen(
        [sys.executable, "-c", "import os; print(os.getpid())"],
        stdout=subprocess.PIPE,
        text=True,
        preexec_fn=cpu_weights.chain(join, after),
    )
    out, _ = child.communicate(timeout=30)
    assert (directory / "cgroup.procs").read_text() == out.strip() == order.read_text()
    assert int(out) != os.getpid()

"""`fleet calibrate --limits`: fit Eq. 1's CPU limit so p95 <= fraction * Ts under a real quota.

Kubernetes turns a container's CPU limit into a CFS quota (``limit * cfs_period`` of CPU time
per period). `fleet calibrate` fits the constants from unthrottled solves; this mode checks
them where it matters: for each agent count it runs a paced closed loop (one solve per
``samplingTime``, as a deployed CNMPC) in a child process inside a cgroup whose quota is a
candidate limit, and bisects the smallest limit whose p95 solve time stays within
``fraction * samplingTime``. A line through those needed limits (Eq. 1b's slope ``a`` and an
offset ``cpuMax`` that covers every count) is verified by one more run per count at the
limit Eq. 1 then computes, and printed as a Fleet spec fragment.

`needed_limits`' search and `fit_limits` are pure; `QuotaGroup` is the cgroup shell (v1
``cpu`` controller or v2 ``cpu.max``; root needed).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import subprocess
import sys
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cnmpc_fleet.spec.model import NmpcSpec, ResourceModel
from fleet_operator.resources import agent_scale, controller_resources

CGROUP_V1_CPU = Path("/sys/fs/cgroup/cpu")
CGROUP_V1_CPUACCT = Path("/sys/fs/cgroup/cpuacct")
CGROUP_V2 = Path("/sys/fs/cgroup")
CFS_PERIOD_US = 100_000
"""The kubelet's CFS period (100 ms), so a limit of L cores is a quota of L * 100 ms."""
LOOP = "loop"
"""What the child prints once its controller is built and the paced loop starts."""
SEARCH_STEPS = 5
"""Bisection steps per agent count (the limit is then known to 1/32 of the bracket)."""

Measure = Callable[[int, float], "QuotaRun"]
"""Run ``agents`` under a limit of ``cores``; return what it measured."""


@dataclass(frozen=True)
class QuotaRun:
    """One paced run under one quota."""

    agents: int
    limit_cores: float
    p95_s: float
    median_s: float
    deadline_misses: int
    steps: int
    throttled_periods: int = 0


def fits(run: QuotaRun, sampling_time: float, fraction: float) -> bool:
    """Say whether the run's p95 stayed within ``fraction`` of the period."""
    return run.p95_s <= fraction * sampling_time


def needed_limit(
    agents: int,
    measure: Measure,
    sampling_time: float,
    fraction: float,
    low: float,
    high: float,
    steps: int = SEARCH_STEPS,
) -> tuple[float | None, list[QuotaRun]]:
    """Bisect the smallest limit [cores] in [low, high] that fits; None if ``high`` does not."""
    runs = [measure(agents, high)]
    if not fits(runs[-1], sampling_time, fraction):
        return None, runs
    for _ in range(steps):
        middle = (low + high) / 2
        runs.append(measure(agents, middle))
        if fits(runs[-1], sampling_time, fraction):
            high = middle
        else:
            low = middle
    return high, runs


def fit_limits(needed: dict[int, float], base: ResourceModel) -> ResourceModel:
    """Return ``base`` with ``cpuPerAgent`` and ``cpuMax`` so Eq. 1b covers every needed limit.

    ``a`` is the least-squares slope of the needed limits over Eq. 1's scale ``s`` (>= 0);
    ``cpuMax`` the smallest offset with ``a * s(x) + cpuMax >= needed(x)`` for every count.
    Requests keep their slope relation: ``cpuMin`` is lowered to ``cpuMax`` if above it.
    """
    if not needed:
        raise ValueError("no agent count fitted under any limit tried")
    scales = {x: agent_scale(x, base.horizon_factor) for x in needed}
    slope = 0.0
    if len(needed) >= 2:
        xs = [scales[x] for x in needed]
        ys = [needed[x] for x in needed]
        mean_x, mean_y = sum(xs) / len(xs), sum(ys) / len(ys)
        spread = sum((x - mean_x) ** 2 for x in xs)
        if spread > 0:
            slope = max(
                sum((x - mean_x) * (y - mean_y) for x, y in zip(xs, ys, strict=True)) / spread, 0.0
            )
    offset = max(needed[x] - slope * scales[x] for x in needed)
    cpu_max = math.ceil(offset * 1000) / 1000
    return dataclasses.replace(
        base,
        cpu_per_agent=round(slope, 4),
        cpu_max=cpu_max,
        cpu_min=min(base.cpu_min, cpu_max),
    )


def limit_cores(agents: int, resources: ResourceModel) -> float:
    """Return the CPU limit [cores] Eq. 1b (with the caps) gives ``agents``."""
    return float(controller_resources(agents, resources).limits.millicores) / 1000


def core_shortfall(
    layouts: dict[str, Sequence[int]], resources: ResourceModel, cores: int
) -> list[str]:
    """Say, per layout (controllers' agent counts), when its limits exceed this machine."""
    notes = []
    for name, counts in layouts.items():
        total = sum(limit_cores(x, resources) for x in counts)
        requests = sum(controller_resources(x, resources).requests.millicores for x in counts)
        if total > cores:
            notes.append(
                f"{name}: the limits add up to {total:.2f} cores (requests "
                f"{requests / 1000:.2f}) but this machine has {cores}; they cannot all be "
                "met at once here"
            )
    return notes


def _weight_v2(shares: int) -> int:
    """Convert cgroup v1 shares to a v2 weight (the kubelet's formula)."""
    return max(1, min(10000, 1 + (shares - 2) * 9999 // 262142))


class NodeGroup:
    """The parent of a node's pod cgroups, weighted like the kubelet's ``kubepods``.

    The kubelet puts every pod under one cgroup whose CPU weight is the node's allocatable
    CPU (1024 shares per core): together the pods get that weight against everything else on
    the machine, and each pod's own weight (its request) splits it among them.
    """

    def __init__(self, cores: float, prefix: str = "fleet-kubepods-") -> None:
        self.name = f"{prefix}{uuid.uuid4().hex[:8]}"
        self.version = 1 if CGROUP_V1_CPU.joinpath("cpu.cfs_quota_us").exists() else 2
        shares = max(int(cores * 1024), 2)
        if self.version == 1:
            self.paths = [CGROUP_V1_CPU / self.name]
            if CGROUP_V1_CPUACCT.joinpath("cpuacct.usage").exists():
                self.paths.append(CGROUP_V1_CPUACCT / self.name)
            for path in self.paths:
                path.mkdir()
            (self.paths[0] / "cpu.shares").write_text(str(shares))
        else:
            self.paths = [CGROUP_V2 / self.name]
            self.paths[0].mkdir()
            (self.paths[0] / "cpu.weight").write_text(str(_weight_v2(shares)))
            (self.paths[0] / "cgroup.subtree_control").write_text("+cpu")

    def close(self) -> None:
        """Remove the group (its children first)."""
        for path in self.paths:
            path.rmdir()


class QuotaGroup:
    """A cgroup with a CFS quota, for one child process at a time (root needed)."""

    def __init__(
        self,
        cores: float,
        request_cores: float | None = None,
        parent: NodeGroup | None = None,
        prefix: str = "fleet-calibrate-",
    ) -> None:
        self.version = 1 if CGROUP_V1_CPU.joinpath("cpu.cfs_quota_us").exists() else 2
        top = CGROUP_V1_CPU if self.version == 1 else CGROUP_V2
        name = f"{prefix}{uuid.uuid4().hex[:8]}"
        relative = Path(parent.name, name) if parent else Path(name)
        self.path = top / relative
        self.path.mkdir()
        self.accounting: Path | None = None
        """cgroup v1 keeps CPU usage in the separate cpuacct hierarchy"""
        if self.version == 1 and CGROUP_V1_CPUACCT.joinpath("cpuacct.usage").exists():
            self.accounting = CGROUP_V1_CPUACCT / relative
            if not self.accounting.exists():
                self.accounting.mkdir()
        quota = max(int(cores * CFS_PERIOD_US), 1000)
        if self.version == 1:
            (self.path / "cpu.cfs_period_us").write_text(str(CFS_PERIOD_US))
            (self.path / "cpu.cfs_quota_us").write_text(str(quota))
            if request_cores is not None:
                # the kubelet's weight for a request: 1024 shares per core
                (self.path / "cpu.shares").write_text(str(max(int(request_cores * 1024), 2)))
        else:
            (self.path / "cpu.max").write_text(f"{quota} {CFS_PERIOD_US}")
            if request_cores is not None:
                weight = _weight_v2(max(int(request_cores * 1024), 2))
                (self.path / "cpu.weight").write_text(str(weight))

    def join(self) -> None:
        """Move the calling process into the group (run in the child before exec)."""
        self.add(os.getpid())

    def add(self, pid: int) -> None:
        """Move process ``pid`` (all its threads) into the group."""
        (self.path / "cgroup.procs").write_text(str(pid))
        if self.accounting is not None:
            (self.accounting / "cgroup.procs").write_text(str(pid))

    def usage_seconds(self) -> float:
        """Return the CPU time the group's processes used so far [s]."""
        if self.accounting is not None:
            return int((self.accounting / "cpuacct.usage").read_text()) / 1e9
        for line in (self.path / "cpu.stat").read_text().splitlines():
            key, _, value = line.partition(" ")
            if key == "usage_usec":
                return int(value) / 1e6
        return 0.0

    def throttled(self) -> int:
        """Return the periods in which the group was throttled."""
        for line in (self.path / "cpu.stat").read_text().splitlines():
            key, _, value = line.partition(" ")
            if key == "nr_throttled":
                return int(value)
        return 0

    def close(self) -> None:
        """Remove the group (its process has exited)."""
        self.path.rmdir()
        if self.accounting is not None:
            self.accounting.rmdir()


def measure_under_quota(agents: int, cores: float, steps: int, horizon: int) -> QuotaRun:
    """Run one paced closed loop of ``agents`` in a child process under a quota of ``cores``."""
    group = QuotaGroup(cores)
    try:
        argv = [sys.executable, "-m", "cnmpc_node.calibrate_limits"]
        argv += [str(agents), str(steps), str(horizon)]
        done = subprocess.run(
            argv, capture_output=True, text=True, check=False, preexec_fn=group.join
        )
        if done.returncode:
            raise RuntimeError(f"paced run of {agents} agents failed: {done.stderr.strip()}")
        data = json.loads(done.stdout.strip().splitlines()[-1])
        return QuotaRun(agents, cores, throttled_periods=group.throttled(), **data)
    finally:
        group.close()


def _child(argv: Sequence[str]) -> int:
    """The child: build the controller, fly a paced closed loop, print its solve times."""
    import numpy as np

    from cnmpc_node.closed_loop import SCENARIOS, simulate

    agents, steps, horizon = (int(a) for a in argv)
    spec = NmpcSpec(horizon=horizon)
    result = simulate(
        spec, SCENARIOS["lines"](agents), steps, paced=True, on_loop=lambda: print(LOOP, flush=True)
    )
    times = np.asarray(result.solve_times[1:] or result.solve_times)
    print(
        json.dumps(
            {
                "p95_s": float(np.percentile(times, 95)),
                "median_s": float(np.median(times)),
                "deadline_misses": int(result.deadline_misses),
                "steps": steps,
            }
        )
    )
    return 0


def report(
    needed: dict[int, float | None],
    verified: list[QuotaRun],
    fitted: ResourceModel | None,
    notes: list[str],
) -> dict[str, Any]:
    """Return the JSON report of a limits calibration."""
    return {
        "needed_limit_cores": {str(k): v for k, v in needed.items()},
        "verified": [dataclasses.asdict(r) for r in verified],
        "resources": dataclasses.asdict(fitted) if fitted else None,
        "notes": notes,
    }


def calibrate_limits(
    counts: Sequence[int],
    base: ResourceModel,
    fraction: float,
    measure: Measure,
    progress: Callable[[str], None],
    cores: int,
) -> dict[str, Any]:
    """Bisect each count's needed limit, fit Eq. 1b through them, verify at the fitted limits."""
    period = NmpcSpec().sampling_time
    high = min(base.cpu_cap, float(cores))
    needed: dict[int, float | None] = {}
    for count in counts:
        limit, _ = needed_limit(count, measure, period, fraction, 0.02, high)
        needed[count] = limit
        shown = f"{limit:.3f} cores" if limit is not None else f"more than {high:g} cores"
        progress(f"[calibrate --limits] {count} agents need a limit of {shown}")
    fitting = {k: v for k, v in needed.items() if v is not None}
    notes = [
        f"{k} agents miss p95 <= {fraction:g} x samplingTime even at {high:g} cores "
        "(this machine's cores or cpuCap): no limit makes them fit here"
        for k, v in needed.items()
        if v is None
    ]
    if not fitting:
        return report(needed, [], None, notes)
    fitted = fit_limits(fitting, base)
    verified = []
    for count in fitting:
        run = measure(count, limit_cores(count, fitted))
        verified.append(run)
        verdict = "fits" if fits(run, period, fraction) else "MISSES (noise? rerun)"
        progress(
            f"[calibrate --limits] {count} agents at Eq. 1's limit {run.limit_cores:.3f} cores: "
            f"p95 {run.p95_s * 1e3:.1f} ms, {run.deadline_misses} deadline misses: {verdict}"
        )
    notes += core_shortfall({"3x7 (agentMax 7)": [7, 7, 7], "1x21": [21]}, fitted, cores)
    result = report(needed, verified, fitted, notes)
    result["agent_max"] = max(fitting)
    return result


if __name__ == "__main__":
    sys.exit(_child(sys.argv[1:]))

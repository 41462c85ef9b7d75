"""`fleet calibrate`: choose agentMax and fit the resource model from measured solves.

The paper picked agentMax by hand. Here the solver benchmark runs for growing agent counts;
agentMax is the largest count whose p95 solve time stays within ``fraction * samplingTime``.
A controller solves once per period on one thread, so it needs ``solve_time / Ts`` cores.
A least-squares line through the median demand (and through the process's resident memory
after each solver is built) gives Eq. 1-2's request constants for the chosen
``horizonFactor`` N: ``cpuPerAgent = slope * (1 - N)``, ``cpuMin`` the intercept. The limit
offset ``cpuMax`` covers the p95 demand of every measured count, with a margin.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from cnmpc_fleet.cli_support.argtypes import bounded_float, bounded_int, int_list
from cnmpc_fleet.cli_support.errors import fail
from cnmpc_fleet.spec.fields import field_info
from cnmpc_fleet.spec.model import NmpcSpec, ResourceModel

Progress = Callable[[str], None]
LIMIT_MARGIN = 1.25
"""Head-room of the limits over the worst measured demand."""
SOLVER_CHOICES = field_info(
    next(f for f in dataclasses.fields(NmpcSpec) if f.name == "solver")
).enum
"""The solvers the spec model allows (``nmpc.solver``)."""
MIN_CPU = 0.05
"""Smallest request we suggest [cores]: the node's own loop and DDS need some CPU."""


@dataclass(frozen=True)
class Sample:
    """What one agent count measured: solve times [s] and resident memory [MiB]."""

    agents: int
    median_s: float
    p95_s: float
    rss_mib: float


def largest_agent_max(
    samples: Sequence[Sample], sampling_time: float, fraction: float
) -> int | None:
    """Return the largest agent count whose p95 fits ``fraction`` of the period.

    ``None`` when no measured count fits, not even one agent: no agentMax is safe then, and
    pretending 1 would hide that every controller misses its budget.
    """
    fitting = [s.agents for s in samples if s.p95_s <= fraction * sampling_time]
    return max(fitting, default=None)


def _line(xs: Sequence[float], ys: Sequence[float]) -> tuple[float, float]:
    """Least-squares ``y = intercept + slope * (x - 1)``, slope clipped at zero."""
    if len(xs) < 2:
        return float(ys[0]), 0.0
    slope = max(float(np.polyfit(np.asarray(xs) - 1.0, np.asarray(ys), 1)[0]), 0.0)
    return float(np.mean(np.asarray(ys) - slope * (np.asarray(xs) - 1.0))), slope


def fit_resources(
    samples: Sequence[Sample], sampling_time: float, base: ResourceModel
) -> ResourceModel:
    """Fit Eq. 1-2 to the samples for ``base.horizon_factor``; caps are kept from ``base``."""
    xs = [float(s.agents) for s in samples]
    scale = 1.0 - base.horizon_factor
    cpu_req0, cpu_slope = _line(xs, [s.median_s / sampling_time for s in samples])
    if any(not np.isfinite(s.rss_mib) for s in samples):  # a bench report without memory
        samples = [dataclasses.replace(s, rss_mib=float(base.mem_min)) for s in samples]
    mem0, mem_slope = _line(xs, [s.rss_mib for s in samples])
    cpu_min = max(round(cpu_req0, 3), MIN_CPU)
    mem_min = max(round(mem0), 1)
    # Limits share the request's slope (Eq. 1-2), so their offset must cover the worst
    # measured count: the envelope of p95 demand (and memory) above the request line.
    cpu_envelope = max(s.p95_s / sampling_time - cpu_slope * (s.agents - 1) for s in samples)
    mem_envelope = max(s.rss_mib - mem_slope * (s.agents - 1) for s in samples)
    return dataclasses.replace(
        base,
        cpu_per_agent=round(cpu_slope * scale, 4),
        mem_per_agent=round(mem_slope * scale, 2),
        cpu_min=cpu_min,
        cpu_max=max(round(cpu_envelope * LIMIT_MARGIN, 3), cpu_min),
        mem_min=mem_min,
        mem_max=max(round(mem_envelope * LIMIT_MARGIN), mem_min),
    )


def spec_fragment(agent_max: int, resources: ResourceModel) -> dict[str, Any]:
    """Return the Fleet spec fragment to paste into a manifest."""
    from cnmpc_fleet.spec.parse import spec_to_dict

    fitted = spec_to_dict(resources)
    keep = ("cpuPerAgent", "memPerAgent", "horizonFactor", "cpuMin", "cpuMax", "memMin", "memMax")
    return {"spec": {"agentMax": agent_max, "resources": {k: fitted[k] for k in keep}}}


def resident_mib() -> float:
    """Return this process's resident set size [MiB] (Linux)."""
    pages = int(Path("/proc/self/statm").read_text().split()[1])
    import os

    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def measure(
    counts: Sequence[int], horizon: int, steps: int, solver: str | None, progress: Progress
) -> list[Sample]:
    """Run the closed-loop solver benchmark for each count, stopping past twice the period."""
    from cnmpc_node.bench_solver import bench_one
    from cnmpc_node.solver import DEFAULT_SOLVER

    spec = NmpcSpec(horizon=horizon)
    samples: list[Sample] = []
    for count in counts:
        row = bench_one(horizon, count, solver or DEFAULT_SOLVER, steps, "lines", spec.time_budget)
        samples.append(Sample(count, row["median_ms"] / 1e3, row["p95_ms"] / 1e3, resident_mib()))
        progress(
            f"[calibrate] {count} agents: median {row['median_ms']:.1f} ms, "
            f"p95 {row['p95_ms']:.1f} ms, rss {samples[-1].rss_mib:.0f} MiB"
        )
        if samples[-1].p95_s > 2 * spec.sampling_time:
            break
    return samples


def samples_from_bench(report: dict[str, Any], horizon: int, solver: str) -> list[Sample]:
    """Read the samples of one solver and horizon from a ``fleet bench solver`` grid report
    (``bench-solver.json``), so a scale run (agents 1..21, horizons 20 and 40) feeds the
    agentMax choice without solving again. Rows without ``rss_mib`` give NaN memory."""
    rows = [
        r
        for r in report.get("results", [])
        if r.get("solver") == solver and r.get("horizon") == horizon and "p95_ms" in r
    ]
    return [
        Sample(
            int(r["agents"]),
            r["median_ms"] / 1e3,
            r["p95_ms"] / 1e3,
            float(r.get("rss_mib", float("nan"))),
        )
        for r in sorted(rows, key=lambda r: r["agents"])
    ]


def add_subcommand(subparsers: Any) -> None:
    """Register ``calibrate`` on the ``fleet`` parser."""
    parser = subparsers.add_parser(
        "calibrate",
        help="derive agentMax and resource parameters",
        description="Measure the solver for growing agent counts; print the largest agentMax "
        "whose p95 solve fits FRACTION * samplingTime and the fitted resource model. Exits 1 "
        "when no count fits, not even one agent.",
    )
    parser.add_argument(
        "--agents",
        type=int_list(1, 1000),
        default=[1, 2, 3, 4, 5, 6, 7, 8, 10, 12, 14],
        metavar="N[,N...]",
        help="agent counts to measure, comma-separated (default 1,2,3,4,5,6,7,8,10,12,14)",
    )
    parser.add_argument(
        "--horizon",
        type=bounded_int(1, 200),
        default=NmpcSpec().horizon,
        help=f"prediction horizon in steps (default {NmpcSpec().horizon})",
    )
    parser.add_argument(
        "--steps",
        type=bounded_int(2, 100_000),
        default=40,
        help="closed-loop steps per count (default 40)",
    )
    parser.add_argument(
        "--fraction",
        type=bounded_float(0.0, 1.0, low_open=True),
        default=0.5,
        help="largest share of samplingTime a p95 solve may take, in (0, 1] (default 0.5)",
    )
    parser.add_argument(
        "--horizon-factor",
        type=float,
        default=ResourceModel().horizon_factor,
        help="the paper's N to express the fit in, in [0, 1) "
        f"(default {ResourceModel().horizon_factor})",
    )
    parser.add_argument(
        "--solver",
        choices=SOLVER_CHOICES,
        default=None,
        help=f"solver to calibrate (default {NmpcSpec().solver})",
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=Path("results"),
        metavar="DIR",
        help="where calibrate.json goes (default results)",
    )
    parser.add_argument(
        "--from-bench",
        type=Path,
        default=None,
        metavar="JSON",
        help="take the samples of --solver at --horizon from a fleet bench solver report "
        "(bench-solver.json, e.g. the scale run) instead of measuring",
    )
    parser.add_argument(
        "--limits",
        action="store_true",
        help="instead: under a real CFS quota (a cgroup, root needed), bisect each count's "
        "smallest CPU limit whose paced p95 fits --fraction * samplingTime and fit Eq. 1b's "
        "cpuPerAgent and cpuMax through them (cnmpc_node/calibrate_limits.py)",
    )
    parser.set_defaults(func=_main)


def _main(args: argparse.Namespace) -> int:
    if not 0.0 <= args.horizon_factor < 1.0:
        fail("fleet calibrate", f"--horizon-factor: must be in [0, 1) (got {args.horizon_factor})")
    counts = sorted(args.agents)
    if args.limits:
        return _main_limits(args, counts)
    if args.from_bench is not None:
        try:
            report = json.loads(args.from_bench.read_text())
        except (OSError, ValueError) as error:
            fail("fleet calibrate", f"--from-bench: cannot read {args.from_bench} ({error})")
        solver = args.solver or NmpcSpec().solver
        samples = samples_from_bench(report, args.horizon, solver)
        if not samples:
            fail(
                "fleet calibrate",
                f"--from-bench: {args.from_bench} has no {solver} rows at horizon {args.horizon}",
            )
    else:
        samples = measure(
            counts, args.horizon, args.steps, args.solver, lambda line: print(line, flush=True)
        )
    period = NmpcSpec().sampling_time
    agent_max = largest_agent_max(samples, period, args.fraction)
    base = dataclasses.replace(ResourceModel(), horizon_factor=args.horizon_factor)
    fragment = (
        None
        if agent_max is None
        else spec_fragment(agent_max, fit_resources(samples, period, base))
    )
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "calibrate.json").write_text(
        json.dumps(
            {
                "samples": [dataclasses.asdict(s) for s in samples],
                "fraction": args.fraction,
                "fragment": fragment,
            },
            indent=2,
        )
        + "\n"
    )
    if fragment is None:
        budget_ms = args.fraction * period * 1e3
        fastest = min(samples, key=lambda s: s.p95_s)
        print(
            f"fleet calibrate: no agent count fits: even {fastest.agents} agent(s) took "
            f"{fastest.p95_s * 1e3:.1f} ms at p95, over the budget of {budget_ms:.1f} ms "
            f"({args.fraction:g} x samplingTime); no agentMax is safe on this machine",
            file=sys.stderr,
        )
        return 1
    print(yaml.safe_dump(fragment, sort_keys=False), end="")
    return 0


def _main_limits(args: argparse.Namespace, counts: list[int]) -> int:
    """Run `calibrate_limits` and print its fragment and notes."""
    import os

    from cnmpc_fleet.cli_support.errors import fail
    from cnmpc_node.calibrate_limits import calibrate_limits, measure_under_quota

    if os.geteuid() != 0:
        fail("fleet calibrate", "--limits: needs root (it makes cgroups with a CPU quota)")
    cores = os.cpu_count() or 1
    base = dataclasses.replace(ResourceModel(), horizon_factor=args.horizon_factor)
    result = calibrate_limits(
        counts,
        base,
        args.fraction,
        lambda agents, limit: measure_under_quota(agents, limit, args.steps, args.horizon),
        lambda line: print(line, flush=True),
        cores,
    )
    result["fraction"], result["cores"] = args.fraction, cores
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "calibrate-limits.json").write_text(json.dumps(result, indent=2) + "\n")
    for note in result["notes"]:
        print(f"NOTE: {note}")
    if result["resources"] is None:
        return 1
    fitted = ResourceModel(**result["resources"])
    print(yaml.safe_dump(spec_fragment(result["agent_max"], fitted), sort_keys=False), end="")
    return 0

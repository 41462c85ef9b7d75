"""`fleet bench solver`: solve time, safety and tracking of each CNMPC solver, side by side.

For every horizon, agent count and solver, in one process: build the solver, time a cold
solve from hover at the scenario's start, hand that plan over to a controller (as after a
migration) and fly the crossing scenario in closed loop with the model as the plant at
100 Hz. Solves get a generous budget (``--time-budget``) so the raw solve times are
measured; deadline misses are counted against the spec's real ``timeBudget``. Single
thread: OMP_NUM_THREADS=1 is set before numpy or CasADi load their BLAS.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import dataclasses
import json
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from cnmpc_fleet.bench.report import BUSY_HINT, machine_load, machine_was_busy
from cnmpc_fleet.cli_support.argtypes import bounded_float, bounded_int, choice_list, int_list
from cnmpc_fleet.spec.fields import field_info
from cnmpc_fleet.spec.model import NmpcSpec
from cnmpc_node.stats import spread

if TYPE_CHECKING:
    from cnmpc_node.closed_loop import ClosedLoopResult, Scenario
    from cnmpc_node.model import FloatArray

SOLVER_NAMES: tuple[str, ...] = next(
    field_info(f).enum or () for f in dataclasses.fields(NmpcSpec) if f.name == "solver"
)
"""The solver names, read from the spec so that registering the command loads no CasADi."""
DEFAULT_SOLVER = NmpcSpec().solver
BASELINE_SOLVERS = ("ipopt-warm", "panoc")
"""Benchmark-only solvers (:data:`cnmpc_node.solver.BASELINE_SOLVERS`, named here so that
registering the command loads no CasADi)."""
BENCH_SOLVERS = SOLVER_NAMES + BASELINE_SOLVERS
DEFAULT_SOLVERS = ("sqp-corridor", "ipopt-warm", "ipopt")
SCENARIO_NAMES = ("circle", "lines")

Progress = Callable[[int, int, str], None]
"""Called as (runs done, runs in total, what runs next)."""
BASELINE = "ipopt-warm"
"""The headline baseline: IPOPT tuned and warm-started in the primal and the dual."""
REFERENCES = ("ipopt-warm", "panoc", "ipopt")
"""Every solver the default one is compared with, when it ran."""
MEASURE_BUDGET = 1.0
"""Budget [s] of every closed-loop solve while measuring: long enough for the baseline."""
COLD_BUDGET = 30.0
"""Budget [s] of the cold solve, so that every solver's closed loop starts from its own plan
(the notes measured 11-44 s for IPOPT's first solve from a poor guess at 10+ agents)."""


MIGRATION_STEPS = (5, 10, 15, 20, 25)
"""Steps of a lockstep run at which the agents are also handed over to a new controller
(:func:`cnmpc_node.closed_loop.simulate`'s ``migrations``); with the run's own first solve
after its hand-over, up to six first solves after a migration per run, mid-manoeuvre as
well as at the start."""


def first_solves(result: ClosedLoopResult, steady_wall_ms: FloatArray) -> dict[str, Any]:
    """Return the first solves after a migration against the steady solves of the run.

    The samples are the hand-overs of ``result.migrations`` (or the run's first solve alone
    when it has none). Their median, in wall and in CPU time, is set against the p95 of the
    run's solves after its first (``steady_wall_ms``, and its CPU times): a single wall sample
    on a shared machine is as much the scheduler's as the solver's.
    """
    steady_cpu = np.asarray(result.cpu_times[1:] or result.cpu_times, dtype=float) * 1e3
    if result.migrations:
        wall = np.array([m[1] for m in result.migrations]) * 1e3
        cpu = np.array([m[2] for m in result.migrations]) * 1e3
        steps = [int(m[0]) for m in result.migrations]
    else:
        wall = np.asarray(result.solve_times[:1], dtype=float) * 1e3
        cpu = np.asarray(result.cpu_times[:1], dtype=float) * 1e3
        steps = [0]
    steady_wall_p95 = float(np.percentile(steady_wall_ms, 95))
    steady_cpu_p95 = float(np.percentile(steady_cpu, 95))
    return {
        "first_solve_ms": float(np.median(wall)),
        "first_solve": {
            "steps": steps,
            "wall_ms": [float(t) for t in wall],
            "cpu_ms": [float(t) for t in cpu],
            "median_wall_ms": float(np.median(wall)),
            "median_cpu_ms": float(np.median(cpu)),
        },
        "cpu_ms": spread(steady_cpu),
        "first_over_steady_p95": float(np.median(wall)) / max(steady_wall_p95, 1e-9),
        "first_over_steady_p95_cpu": float(np.median(cpu)) / max(steady_cpu_p95, 1e-9),
    }


def _quiet(done: int, total: int, label: str) -> None:
    """Report nothing (the default progress callback)."""


def cold_start(spec: NmpcSpec, scenario: Scenario, solver: str) -> tuple[dict[str, Any], Any]:
    """Build the solver and time one solve from hover at the start; return stats and plan."""
    from cnmpc_node.model import NX, ModelParameters, hover_input
    from cnmpc_node.solver import NmpcSolver

    built = time.perf_counter()
    nmpc = NmpcSolver(spec, scenario.agents, solver)
    build_time = time.perf_counter() - built
    nmpc.warm_up()
    x0 = np.zeros((scenario.agents, NX))
    x0[:, :3] = scenario.start
    refs = np.zeros_like(x0)
    refs[:, :3] = scenario.goals
    u_prev = np.tile(hover_input(ModelParameters.from_spec(spec)), (scenario.agents, 1))
    solution = nmpc.solve(x0, refs, u_prev)
    stats = {
        "build_s": build_time,
        "cold_solve_s": solution.solve_time,
        "cold_status": solution.status,
        "cold_iterations": solution.iterations,
    }
    return stats, (solution.as_plan() if solution.success else None)


def summarize(result: ClosedLoopResult, nominal_budget: float) -> dict[str, Any]:
    """Reduce a closed-loop run to the numbers the table shows (times in ms)."""
    steady = np.asarray(result.solve_times[1:], dtype=float) * 1e3
    return {
        **first_solves(result, steady),
        "median_ms": float(np.median(steady)),
        "p95_ms": float(np.percentile(steady, 95)),
        "max_ms": float(np.max(steady)),
        "iterations_mean": float(np.mean(result.iterations)),
        "iterations_max": int(np.max(result.iterations)),
        "deadline_misses": int(np.sum(np.asarray(result.solve_times) > nominal_budget)),
        "fallbacks": result.fallbacks,
        "min_separation_m": result.min_separation,
        "final_error_m": result.final_error,
        "reach_time_s": result.reach_time,
    }


def bench_one(
    horizon: int,
    agents: int,
    solver: str,
    steps: int,
    scenario_kind: str,
    budget: float,
    repeats: int = 1,
) -> dict[str, Any]:
    """Measure one (horizon, agents, solver) combination (``repeats``: as for scenario
    files, `flight_repeats`)."""
    from cnmpc_node.closed_loop import SCENARIOS, simulate
    from cnmpc_node.flight_repeats import fly_repeated

    nominal = NmpcSpec(horizon=horizon)
    spec = dataclasses.replace(nominal, time_budget=budget, solver=solver)
    scenario = SCENARIOS[scenario_kind](agents)
    cold_spec = dataclasses.replace(spec, time_budget=max(budget, COLD_BUDGET))
    cold, plan = cold_start(cold_spec, scenario, solver)
    repeated = fly_repeated(
        lambda: simulate(spec, scenario, steps, solver, handover=plan, migrations=MIGRATION_STEPS),
        repeats,
    )
    result = repeated.result
    row: dict[str, Any] = {
        "horizon": horizon,
        "agents": agents,
        "solver": solver,
        "scenario": scenario.name,
        "steps": steps,
    }
    row.update(cold)
    row.update(summarize(result, nominal.time_budget))
    row["repeats"] = repeated.summary()
    row["cold_over_steady_p95"] = row["cold_solve_s"] * 1e3 / max(row["p95_ms"], 1e-9)
    from cnmpc_node.calibrate import resident_mib

    row["rss_mib"] = resident_mib()
    return row


def speedups(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Return the default solver's speed-up over each reference per (horizon, agents)."""
    found = {(r["horizon"], r["agents"], r["solver"]): r for r in rows if "p95_ms" in r}
    out = []
    for (horizon, agents, solver), fast in found.items():
        if solver != DEFAULT_SOLVER:
            continue
        for reference in REFERENCES:
            base = found.get((horizon, agents, reference))
            if base is None:
                continue
            out.append(
                {
                    "horizon": horizon,
                    "agents": agents,
                    "baseline": reference,
                    "median_speedup": base["median_ms"] / fast["median_ms"],
                    "p95_speedup": base["p95_ms"] / fast["p95_ms"],
                }
            )
    return out


def growth_exponents(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Fit ``p95 = c * agents^k`` (and the median) per solver and horizon, least squares in
    log-log over the counts from 2 agents on (one agent has no pairs)."""
    out = []
    keys = sorted({(r["solver"], r["horizon"]) for r in rows if "p95_ms" in r})
    for solver, horizon in keys:
        line = [
            r
            for r in rows
            if r.get("solver") == solver and r.get("horizon") == horizon and "p95_ms" in r
        ]
        line = [r for r in line if r["agents"] >= 2]
        if len(line) < 2:
            continue
        x = np.log([r["agents"] for r in line])
        fit = {
            name: float(np.polyfit(x, np.log([r[f"{name}_ms"] for r in line]), 1)[0])
            for name in ("p95", "median")
        }
        out.append(
            {
                "solver": solver,
                "horizon": horizon,
                "agents": [r["agents"] for r in line],
                "p95_exponent": fit["p95"],
                "median_exponent": fit["median"],
            }
        )
    return out


def prepare_panoc(sizes: set[tuple[int, int]], say: Callable[[str], None]) -> set[tuple[int, int]]:
    """Build PANOC for every (agents, horizon) that is not cached; return those ready.

    A missing cargo or opengen is said in one line and nothing is built; a failed build
    is said in one line and that size is left out. Builds take minutes each.
    """
    from cnmpc_node.panoc import (
        PanocUnavailableError,
        build_targets,
        cargo_missing,
        ensure_built,
        is_built,
    )

    missing = cargo_missing()
    if missing and not all(is_built(NmpcSpec(horizon=n), a) for a, n in sizes):
        say(missing)
        return {(a, n) for a, n in sizes if is_built(NmpcSpec(horizon=n), a)}
    ready = set()
    for agents, horizon in sorted(sizes):
        spec = NmpcSpec(horizon=horizon)
        if not is_built(spec, agents):
            target = build_targets()["panoc"]
            say(
                f"building panoc for {agents} agents, horizon {horizon}, CPU target {target} "
                "(minutes, cached after)"
            )
        try:
            ensure_built(spec, agents)
            ready.add((agents, horizon))
        except PanocUnavailableError as error:
            say(str(error))
    return ready


def run(
    agents: list[int],
    horizons: list[int],
    solvers: list[str],
    steps: int,
    out_dir: Path,
    progress: Progress | None = None,
    scenario: str = "lines",
    budget: float = MEASURE_BUDGET,
    say: Callable[[str], None] = print,
    repeats: int = 1,
) -> dict[str, Any]:
    """Run the benchmark grid, write JSON and PNG into ``out_dir`` and return the report.

    A solver whose p95 exceeded the measuring budget at some agent count is not run at
    larger counts of the same horizon (it would only time out); those rows say so.
    """
    report_progress = progress or _quiet
    unknown = sorted(set(solvers) - set(BENCH_SOLVERS))
    if unknown:
        raise ValueError(f"unknown solvers {unknown}; choose from {', '.join(BENCH_SOLVERS)}")
    panoc_ready: set[tuple[int, int]] = set()
    if "panoc" in solvers:
        panoc_ready = prepare_panoc({(a, n) for a in agents for n in horizons}, say)
    load_before = machine_load()
    rows: list[dict[str, Any]] = []
    total = len(agents) * len(horizons) * len(solvers)
    for horizon in horizons:
        too_slow: set[str] = set()
        for count in sorted(agents):
            for solver in solvers:
                report_progress(len(rows), total, f"N={horizon} agents={count} {solver}")
                if solver == "panoc" and (count, horizon) not in panoc_ready:
                    rows.append(
                        {
                            "horizon": horizon,
                            "agents": count,
                            "solver": solver,
                            "skipped": "panoc not built (see the line above)",
                        }
                    )
                    continue
                if solver in too_slow:
                    rows.append(
                        {
                            "horizon": horizon,
                            "agents": count,
                            "solver": solver,
                            "skipped": "p95 above the budget at fewer agents",
                        }
                    )
                    continue
                row = bench_one(horizon, count, solver, steps, scenario, budget, repeats)
                rows.append(row)
                if row["p95_ms"] > budget * 1e3:
                    too_slow.add(solver)
    report_progress(total, total, "done")
    from cnmpc_node.panoc import build_targets

    machine = {"before": load_before, "after": machine_load()}
    report = {
        "scenario": scenario,
        "steps": steps,
        "measure_budget_s": budget,
        "nominal_budget_s": NmpcSpec().time_budget,
        "machine": machine,
        "builds": build_targets(),
        "machine_busy": machine_was_busy(machine),
        "repeats": repeats,
        "results": rows,
        "speedup_default_over_baseline": speedups(rows),
        "growth": growth_exponents(rows),
    }
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "bench-solver.json").write_text(json.dumps(report, indent=2) + "\n")
    plot(rows, out_dir / "bench-solver.png")
    return report


def plot(rows: Sequence[dict[str, Any]], path: Path) -> None:
    """Save p95 (solid) and median (dotted) solve time against agents, one panel per horizon.

    A cross marks runs that fell back on most steps: their times are the budget, not a solve.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    measured = [r for r in rows if "p95_ms" in r]
    horizons = sorted({r["horizon"] for r in measured})
    fig, axes = plt.subplots(
        1, max(len(horizons), 1), figsize=(6 * max(len(horizons), 1), 4.5), squeeze=False
    )
    for ax, horizon in zip(axes[0], horizons, strict=False):
        for solver in sorted({r["solver"] for r in measured}):
            line = sorted(
                (r for r in measured if r["solver"] == solver and r["horizon"] == horizon),
                key=lambda r: r["agents"],
            )
            x = [r["agents"] for r in line]
            drawn = ax.plot(x, [r["p95_ms"] for r in line], marker="o", label=f"{solver} p95")
            ax.plot(x, [r["median_ms"] for r in line], linestyle=":", color=drawn[0].get_color())
            failed = [r for r in line if r["fallbacks"] > r["steps"] / 2]
            ax.plot(
                [r["agents"] for r in failed],
                [r["p95_ms"] for r in failed],
                "kx",
                markersize=10,
                label="_nolegend_" if not failed else f"{solver}: timed out",
            )
        ax.axhline(
            NmpcSpec().time_budget * 1e3,
            color="grey",
            linewidth=0.8,
            linestyle="--",
            label="timeBudget",
        )
        ax.set_yscale("log")
        ax.set_xlabel("agents per CNMPC")
        ax.set_ylabel("solve time [ms]")
        ax.set_title(f"horizon {horizon}")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def render_table(report: dict[str, Any]) -> Any:
    """Return a rich table of the report."""
    from rich.table import Table

    table = Table(
        title=f"CNMPC solvers, {report['scenario']} swap, "
        f"{report['steps']} closed-loop steps (times in ms)"
    )
    columns = (
        "N",
        "agents",
        "solver",
        "median",
        "p95",
        "max",
        "iters",
        "misses",
        "fallb.",
        "min sep [m]",
        "err [m]",
        "reach [s]",
        "cold",
        "first/p95",
        "CPU",
    )
    for column in columns:
        table.add_column(column, justify="right" if column != "solver" else "left")
    for r in report["results"]:
        if "skipped" in r:
            table.add_row(str(r["horizon"]), str(r["agents"]), r["solver"], r["skipped"])
            continue
        reach = "-" if r["reach_time_s"] is None else f"{r['reach_time_s']:.1f}"
        table.add_row(
            str(r["horizon"]),
            str(r["agents"]),
            r["solver"],
            f"{r['median_ms']:.1f}",
            f"{r['p95_ms']:.1f}",
            f"{r['max_ms']:.1f}",
            f"{r['iterations_mean']:.1f}",
            str(r["deadline_misses"]),
            str(r["fallbacks"]),
            f"{r['min_separation_m']:.3f}",
            f"{r['final_error_m']:.3f}",
            reach,
            f"{r['cold_solve_s'] * 1e3:.1f}",
            f"{r['first_over_steady_p95']:.1f}",
            f"{r['first_over_steady_p95_cpu']:.1f}",
        )
    return table


def add_bench(subparsers: Any) -> None:
    """Register the ``solver`` benchmark on a ``fleet bench`` sub-parser group."""
    parser = subparsers.add_parser(
        "solver",
        help="time every CNMPC solver on crossing scenarios or scenario files, closed loop",
        description=__doc__.splitlines()[0] if __doc__ else None,
    )
    parser.add_argument(
        "--agents",
        type=int_list(1, 100),
        default=[1, 2, 4, 7, 10, 14],
        help="agent counts, comma-separated (default 1,2,4,7,10,14)",
    )
    parser.add_argument(
        "--horizon",
        type=int_list(1, 200),
        default=[20, 40],
        help="horizons in steps, comma-separated (default 20,40; the first with --scenario FILE)",
    )
    parser.add_argument(
        "--solvers",
        type=choice_list(BENCH_SOLVERS),
        default=list(DEFAULT_SOLVERS),
        help=f"solvers, comma-separated, from {','.join(BENCH_SOLVERS)} "
        f"(default {','.join(DEFAULT_SOLVERS)}; panoc is built on first use, minutes)",
    )
    parser.add_argument(
        "--steps", type=bounded_int(2, 100_000), default=80, help="closed-loop steps (default 80)"
    )
    parser.add_argument(
        "--scenario",
        action="extend",
        nargs="+",
        metavar="FILE",
        default=None,
        help="scenario file(s) (YAML, cnmpc_node/README.md; shipped: cnmpc_node/scenarios/), "
        "repeatable; or the grid's crossing pattern: circle or lines (default lines)",
    )
    parser.add_argument(
        "--late-safe",
        action="store_true",
        help=f"with --scenario FILE: fly each file once more with {DEFAULT_SOLVER} as "
        "`fleet cnmpc` does (late-safe mode, real solve times, the spec's timeBudget)",
    )
    parser.add_argument(
        "--repeats",
        type=bounded_int(1, 100),
        default=1,
        help="fly each lockstep run that reaches no deadline this many times and time each "
        "solve by the median of its repeats (the runs are the same flight; with --scenario "
        "FILE flown in rounds over all files and solvers; default 1)",
    )
    parser.add_argument(
        "--max-agents",
        type=_solver_limit,
        action="append",
        default=[],
        metavar="SOLVER=N",
        help="with --scenario FILE: run SOLVER only on files with at most N agents "
        "(repeatable; a slow baseline left out of the large crowds is listed in the JSON)",
    )
    parser.add_argument(
        "--time-budget",
        type=bounded_float(0.0, 60.0, low_open=True),
        default=MEASURE_BUDGET,
        help="budget of each solve while measuring [s] (default 1.0)",
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=Path("results/bench-solver"),
        help="output directory for JSON and PNG (default results/bench-solver)",
    )
    parser.set_defaults(func=_main)


def _solver_limit(text: str) -> tuple[str, int]:
    """Parse ``SOLVER=N`` (a benchmark solver and an agent count of at least 1)."""
    name, sep, count = text.partition("=")
    if not sep or name not in BENCH_SOLVERS or not count.isdigit() or int(count) < 1:
        raise argparse.ArgumentTypeError(
            f"expected SOLVER=N with SOLVER one of {','.join(BENCH_SOLVERS)} and N >= 1, "
            f"got {text!r}"
        )
    return name, int(count)


def _scenario_files(values: list[str]) -> list[Any]:
    """Load every scenario file; a bad one ends the command with its reason."""
    from cnmpc_fleet.cli_support.errors import fail
    from cnmpc_node.scenario_file import ScenarioError, load

    try:
        return [load(Path(value), NmpcSpec().r_safe) for value in values]
    except ScenarioError as error:
        fail("fleet bench solver", f"--scenario: {error}")


def _main(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.progress import Progress as RichProgress

    from cnmpc_fleet.cli_support.errors import fail

    values = args.scenario or ["lines"]
    patterns = [v for v in values if v in SCENARIO_NAMES and not Path(v).exists()]
    if (patterns and len(patterns) != len(values)) or len(patterns) > 1:
        fail("fleet bench solver", "--scenario: give scenario files, or one of circle, lines")
    console = Console(width=max(Console().width, 150))
    if not patterns:
        return _main_files(args, _scenario_files(values), console)
    with RichProgress(console=console, transient=True) as bar:
        task = bar.add_task("benchmark", total=None)

        def progress(done: int, total: int, label: str) -> None:
            bar.update(task, completed=done, total=total, description=label)

        report = run(
            args.agents,
            args.horizon,
            args.solvers,
            args.steps,
            args.out,
            progress,
            scenario=patterns[0],
            budget=args.time_budget,
            say=console.print,
            repeats=args.repeats,
        )
    console.print(render_table(report))
    for speedup in report["speedup_default_over_baseline"]:
        console.print(
            f"N={speedup['horizon']} agents={speedup['agents']}: {DEFAULT_SOLVER} is "
            f"{speedup['median_speedup']:.1f}x faster than {speedup['baseline']} at the "
            f"median, {speedup['p95_speedup']:.1f}x at p95"
        )
    for fit in report["growth"]:
        console.print(
            f"{fit['solver']} N={fit['horizon']}: p95 grows as agents^{fit['p95_exponent']:.2f}"
            f" (median agents^{fit['median_exponent']:.2f})"
        )
    if report["machine_busy"]:
        console.print(f"[yellow]{BUSY_HINT}[/yellow]")
    console.print(f"wrote {args.out / 'bench-solver.json'} and {args.out / 'bench-solver.png'}")
    return 0


def _main_files(args: argparse.Namespace, files: list[Any], console: Any) -> int:
    from rich.progress import Progress as RichProgress

    from cnmpc_node.bench_scenarios import render_table as scenario_table
    from cnmpc_node.bench_scenarios import run_scenarios

    horizon = args.horizon[0]
    solvers = list(args.solvers)
    notes: list[str] = []

    def say(line: str) -> None:
        console.print(line)
        notes.append(line)

    limits: dict[str, int] = dict(args.max_agents)

    def runs(solver: str, agents: int) -> bool:
        return agents <= limits.get(solver, agents)

    for solver, most in sorted(limits.items()):
        if solver in solvers:
            notes.append(f"{solver} only on files with at most {most} agents (--max-agents)")
    ready = {(f.scenario.agents, horizon) for f in files if runs("panoc", f.scenario.agents)}
    if "panoc" in solvers:
        ready = prepare_panoc(ready, say)
    solvers_by_file = {
        f.scenario.name: [
            s
            for s in solvers
            if runs(s, f.scenario.agents)
            and (s != "panoc" or (f.scenario.agents, horizon) in ready)
        ]
        for f in files
    }
    with RichProgress(console=console, transient=True) as bar:
        task = bar.add_task("benchmark", total=None)

        def progress(done: int, total: int, label: str) -> None:
            bar.update(task, completed=done, total=total, description=label)

        report = run_scenarios(
            files,
            solvers_by_file,
            horizon,
            args.out,
            args.time_budget,
            max(args.time_budget, COLD_BUDGET),
            progress,
            notes,
            args.late_safe,
            args.repeats,
        )
    console.print(scenario_table(report))
    for c in report["comparisons"]:
        arrival = "-" if c["arrival_ratio"] is None else f"{c['arrival_ratio']:.2f}x"
        console.print(
            f"{c['scenario']}: {DEFAULT_SOLVER} p95 {c['p95_speedup']:.1f}x faster than "
            f"{c['baseline']}, arrival {arrival} its time"
        )
    if report["machine_busy"]:
        console.print(f"[yellow]{BUSY_HINT}[/yellow]")
    out = args.out
    console.print(f"wrote {out / 'bench-scenarios.json'} and {out / 'bench-scenarios.png'}")
    return 0

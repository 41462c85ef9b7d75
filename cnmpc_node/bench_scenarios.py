"""`fleet bench solver --scenario FILE ...`: every solver on every scenario file, one run.

Per scenario file and solver, in one process: build the solver, time a cold solve from
hover at the start (given a generous budget, so every closed loop starts from its own plan),
hand that plan over to a controller and fly the scenario with the model as the plant at
100 Hz for the file's ``seconds`` (ending 2 s after every agent arrived), with the file's
``delay``. Solves get the measuring budget; deadline misses are counted against the spec's
real ``timeBudget``. The JSON has one entry per scenario and solver, and per scenario the
default solver's p95 and arrival against each baseline's.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from cnmpc_fleet.bench.report import machine_load, machine_was_busy
from cnmpc_fleet.spec.model import NmpcSpec
from cnmpc_node.panoc import build_targets
from cnmpc_node.stats import spread

if TYPE_CHECKING:
    from cnmpc_node.closed_loop import ClosedLoopResult
    from cnmpc_node.flight_repeats import Repeated

REACH = 0.2
"""An agent has arrived within this distance [m] of its goal (``arrival_s``)."""
SETTLE = 2.0
"""Seconds flown after the arrival before a run ends: the hover solves after it say nothing
about the manoeuvre."""
PLANT_RATE = 100.0
"""Plant integration rate [Hz]: the separation is checked at every plant step."""
DEFAULT = "sqp-corridor"
BASELINES = ("ipopt-warm", "panoc", "ipopt")
"""What the default solver is compared with, headline first."""

Progress = Callable[[int, int, str], None]


def _quiet(done: int, total: int, label: str) -> None:
    """Report nothing (the default progress callback)."""


@dataclass(frozen=True)
class Flight:
    """One scenario file and solver, ready to fly: its spec, steps and cold-start plan."""

    scenario_file: Any
    solver: str
    horizon: int
    late_safe: bool
    spec: NmpcSpec
    steps: int
    cold: dict[str, Any]
    plan: Any

    def fly(self) -> ClosedLoopResult:
        """Fly the file once (:func:`closed_loop.simulate`)."""
        from cnmpc_node.bench_solver import MIGRATION_STEPS
        from cnmpc_node.closed_loop import simulate

        return simulate(
            self.spec,
            self.scenario_file.scenario,
            self.steps,
            self.solver,
            delay=self.scenario_file.delay,
            plant_rate=PLANT_RATE,
            reach_tolerance=REACH,
            handover=self.plan,
            stop_after_arrival=SETTLE,
            late_safe=self.late_safe,
            migrations=() if self.late_safe else MIGRATION_STEPS,
        )


def prepare(
    scenario_file: Any,
    solver: str,
    horizon: int,
    budget: float,
    cold_budget: float,
    late_safe: bool = False,
) -> Flight:
    """Build the solver, time its cold solve from hover and keep the plan it hands over.

    ``late_safe`` flies as `fleet cnmpc` does (:func:`closed_loop.simulate` with
    ``late_safe``): real solve times, the spec's own ``timeBudget``, an answer acting at the
    tick after its solve started and the flown plan continuing when it is late.
    """
    from cnmpc_node.bench_solver import cold_start

    nominal = NmpcSpec(horizon=horizon)
    spec = nominal if late_safe else dataclasses.replace(nominal, time_budget=budget)
    scenario = scenario_file.scenario
    cold, plan = cold_start(dataclasses.replace(spec, time_budget=cold_budget), scenario, solver)
    steps = max(1, round(scenario_file.seconds / spec.sampling_time))
    return Flight(scenario_file, solver, horizon, late_safe, spec, steps, cold, plan)


def bench_file(
    scenario_file: Any,
    solver: str,
    horizon: int,
    budget: float,
    cold_budget: float,
    late_safe: bool = False,
    repeats: int = 1,
) -> dict[str, Any]:
    """Fly one scenario file with one solver (:func:`prepare`); return its entry.

    A lockstep flight that reached no deadline is flown ``repeats`` times back to back (the
    rounds of :func:`fly_rounds` for one flight) and every solve's time is the median of its
    repeats (`flight_repeats`); a late-safe flight, whose path depends on its solve times, is
    flown once.
    """
    flight = prepare(scenario_file, solver, horizon, budget, cold_budget, late_safe)
    return entry(flight, fly_rounds([flight], repeats, _quiet, repeats)[0])


def entry(flight: Flight, repeated: Repeated) -> dict[str, Any]:
    """The report's entry of one file and solver from its flights."""
    from cnmpc_node.bench_solver import first_solves

    result = repeated.result
    scenario = flight.scenario_file.scenario
    nominal = NmpcSpec(horizon=flight.horizon)
    times = np.asarray(result.solve_times, dtype=float) * 1e3
    steady = times[1:] if times.size > 1 else times
    statuses: dict[str, int] = {}
    for status in result.statuses:
        key = status.split(":")[0] if status.startswith("fallback") else status
        statuses[key] = statuses.get(key, 0) + 1
    final = np.linalg.norm(result.positions[-1] - scenario.goals, axis=1)
    return {
        "scenario": scenario.name,
        "family": flight.scenario_file.family,
        "solver": flight.solver,
        "mode": "late-safe" if flight.late_safe else "lockstep",
        "agents": scenario.agents,
        "horizon": flight.horizon,
        "seconds": flight.scenario_file.seconds,
        "delay": flight.scenario_file.delay,
        "steps": len(result.solve_times),
        "min_separation_m": float(result.min_separation),
        "arrival_s": result.reach_time,
        "solve_ms": spread(steady),
        "repeats": repeated.summary(),
        **first_solves(result, steady),
        "cold_solve_ms": flight.cold["cold_solve_s"] * 1e3,
        "deadline_misses": int(np.sum(times > nominal.time_budget * 1e3)),
        "fallbacks": int(result.fallbacks),
        "stalls": int(result.stalls),
        "late_ticks": int(result.late_ticks),
        "iterations_mean": float(np.mean(result.iterations)),
        "statuses": statuses,
        "worst_final_error_m": float(np.max(final)),
        "r_safe_m": nominal.r_safe,
    }


def fly_rounds(
    flights: Sequence[Flight], repeats: int, progress: Progress, total: int
) -> list[Repeated]:
    """Fly the flights in ``repeats`` rounds (:func:`flight_repeats.fly_rounds`; late-safe
    flights, whose paths depend on their solve times, only in the first), reporting each
    flight to ``progress`` out of ``total``."""
    from cnmpc_node.flight_repeats import fly_rounds as fly_in_rounds

    done = 0

    def announce(i: int) -> None:
        nonlocal done
        flight = flights[i]
        label = f"{flight.scenario_file.scenario.name} {flight.solver}"
        progress(done, total, f"{label}{' late-safe' if flight.late_safe else ''}")
        done += 1

    rounds = [1 if flight.late_safe else repeats for flight in flights]
    return fly_in_rounds([flight.fly for flight in flights], rounds, announce)


def comparisons(entries: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per scenario: the default solver's p95 speed-up and arrival ratio to each baseline."""
    found = {(e["scenario"], e["solver"]): e for e in entries if e["mode"] == "lockstep"}
    out = []
    for (scenario, solver), fast in found.items():
        if solver != DEFAULT:
            continue
        for baseline in BASELINES:
            base = found.get((scenario, baseline))
            if base is None:
                continue
            arrival = None
            if fast["arrival_s"] is not None and base["arrival_s"] is not None:
                arrival = fast["arrival_s"] / base["arrival_s"]
            out.append(
                {
                    "scenario": scenario,
                    "baseline": baseline,
                    "p95_speedup": base["solve_ms"]["p95"] / fast["solve_ms"]["p95"],
                    "median_speedup": base["solve_ms"]["median"] / fast["solve_ms"]["median"],
                    "arrival_ratio": arrival,
                }
            )
    return out


def run_scenarios(
    files: Sequence[Any],
    solvers: dict[str, list[str]],
    horizon: int,
    out_dir: Path,
    budget: float,
    cold_budget: float,
    progress: Progress | None = None,
    notes: Sequence[str] = (),
    late_safe: bool = False,
    repeats: int = 1,
) -> dict[str, Any]:
    """Fly every file with its solvers (by scenario name), write ``bench-scenarios.json``
    and ``bench-scenarios.png`` into ``out_dir``. With ``late_safe`` each file is flown once
    more by the default solver as `fleet cnmpc` flies it (entry ``mode`` "late-safe"; the
    comparisons use the lockstep entries only). Every solver is built and cold-started first;
    then with ``repeats`` the lockstep flights are flown in rounds (:func:`fly_rounds`) and
    every solve is timed by the median of its rounds (`flight_repeats`)."""
    report_progress = progress or _quiet
    before = machine_load()
    runs = {
        f.scenario.name: [(s, False) for s in solvers[f.scenario.name]]
        + ([(DEFAULT, True)] if late_safe else [])
        for f in files
    }
    flights = [
        prepare(scenario_file, solver, horizon, budget, cold_budget, late)
        for scenario_file in files
        for solver, late in runs[scenario_file.scenario.name]
    ]
    total = len(flights) * repeats
    repeated = fly_rounds(flights, repeats, report_progress, total)
    entries = [entry(flight, r) for flight, r in zip(flights, repeated, strict=True)]
    report_progress(total, total, "done")
    machine = {"before": before, "after": machine_load()}
    report = {
        "horizon": horizon,
        "measure_budget_s": budget,
        "nominal_budget_s": NmpcSpec().time_budget,
        "plant_rate_hz": PLANT_RATE,
        "reach_m": REACH,
        "machine": machine,
        "builds": build_targets(),
        "machine_busy": machine_was_busy(machine),
        "repeats": repeats,
        "notes": list(notes),
        "results": entries,
        "comparisons": comparisons(entries),
    }
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "bench-scenarios.json").write_text(json.dumps(report, indent=2) + "\n")
    plot(entries, out_dir / "bench-scenarios.png")
    return report


def plot(entries: Sequence[dict[str, Any]], path: Path) -> None:
    """Save p95 per scenario (bars, one colour per solver) above the closest approach."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scenarios = list(dict.fromkeys(e["scenario"] for e in entries))
    solvers = list(dict.fromkeys(_label(e) for e in entries))
    found = {(e["scenario"], _label(e)): e for e in entries}
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(max(6, 0.6 * len(scenarios) + 3), 7))
    width = 0.8 / max(len(solvers), 1)
    x = np.arange(len(scenarios))
    for k, solver in enumerate(solvers):
        ran = [found.get((s, solver)) for s in scenarios]
        p95 = [np.nan if e is None else e["solve_ms"]["p95"] for e in ran]
        sep = [np.nan if e is None else e["min_separation_m"] for e in ran]
        top.bar(x + k * width, p95, width, label=solver)
        bottom.bar(x + k * width, sep, width, label=solver)
    top.axhline(NmpcSpec().time_budget * 1e3, color="grey", linestyle="--", linewidth=0.8)
    top.set_yscale("log")
    top.set_ylabel("p95 solve [ms]")
    top.legend(fontsize=8)
    bottom.axhline(NmpcSpec().r_safe, color="red", linestyle="--", linewidth=0.8, label="rSafe")
    bottom.set_ylabel("closest pair [m]")
    for ax in (top, bottom):
        ax.set_xticks(x + 0.4 - width / 2, scenarios, rotation=60, ha="right", fontsize=7)
        ax.grid(True, axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _label(entry: dict[str, Any]) -> str:
    """The solver's name, with " (late-safe)" for an entry flown as `fleet cnmpc` flies."""
    late = entry.get("mode") == "late-safe"
    return f"{entry['solver']} (late-safe)" if late else str(entry["solver"])


def render_table(report: dict[str, Any]) -> Any:
    """Return a rich table of the report."""
    from rich.table import Table

    table = Table(title=f"CNMPC solvers on scenario files, N={report['horizon']} (times in ms)")
    for column in (
        "scenario",
        "solver",
        "median",
        "p95",
        "max",
        "misses",
        "fallb.",
        "min sep [m]",
        "arrival [s]",
        "first",
        "first/p95",
        "CPU",
    ):
        table.add_column(column, justify="left" if column in ("scenario", "solver") else "right")
    for e in report["results"]:
        arrival = "-" if e["arrival_s"] is None else f"{e['arrival_s']:.1f}"
        table.add_row(
            e["scenario"],
            _label(e),
            f"{e['solve_ms']['median']:.1f}",
            f"{e['solve_ms']['p95']:.1f}",
            f"{e['solve_ms']['max']:.1f}",
            str(e["deadline_misses"]),
            str(e["fallbacks"]),
            f"{e['min_separation_m']:.3f}",
            arrival,
            f"{e['first_solve_ms']:.1f}",
            f"{e['first_over_steady_p95']:.1f}",
            f"{e['first_over_steady_p95_cpu']:.1f}",
        )
    return table

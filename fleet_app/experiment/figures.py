"""Figures 5-8 of the paper and the README's numbers, from one run's `ExperimentRecord`.

`summary` and the ``*_data`` functions are pure: a record in, JSON-ready data out (the same
data each PNG draws). `write_figures` renders them with matplotlib and writes, per figure,
``figN-<name>.png`` and ``figN-<name>.json``, plus ``numbers.json``.

- Fig. 6: tracking error per UAV over time, phases shaded, migrations marked;
- Fig. 7: measured uplink, downlink and round-trip delay per agent;
- Fig. 8: each controller's CPU use (its cgroup) against its processing time;
- Fig. 5: CPU use and deadline misses with scheduling (3x7) against without (1x21).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from fleet_app.experiment.record import ExperimentRecord, RecordError, Series

SETTLED_M = 0.2
"""A migrated agent within this distance of its target has settled (the demo's arrival)."""
MIGRATION_WINDOW_S = 10.0
"""How long after a migration its error is looked at."""


def _finite(values: Sequence[float]) -> list[float]:
    return [v for v in values if v is not None and math.isfinite(v)]


def _quantile(values: Sequence[float], q: float) -> float:
    data = sorted(_finite(values))
    if not data:
        return float("nan")
    position = q * (len(data) - 1)
    low = math.floor(position)
    high = min(low + 1, len(data) - 1)
    return data[low] + (data[high] - data[low]) * (position - low)


def _mean(values: Sequence[float]) -> float:
    data = _finite(values)
    return sum(data) / len(data) if data else float("nan")


def _round(value: float, digits: int = 4) -> float | None:
    return round(value, digits) if math.isfinite(value) else None


def tracking_rmse_per_phase(record: ExperimentRecord) -> list[dict[str, Any]]:
    """Return each phase's RMSE [m] over every flying agent and sample in it."""
    rows = []
    time = record.tracking.time
    for phase in record.phases:
        squares = [
            errors[i] ** 2
            for errors in record.tracking.error.values()
            for i, t in enumerate(time)
            if phase.start <= t < phase.end and math.isfinite(errors[i])
        ]
        rmse = math.sqrt(sum(squares) / len(squares)) if squares else float("nan")
        rows.append({"agents": phase.agents, "start": phase.start, "rmse_m": _round(rmse)})
    return rows


def migration_errors(record: ExperimentRecord) -> list[dict[str, Any]]:
    """Return, per migration, its moved agents' worst error and how long it stayed unsettled."""
    rows = []
    time = record.tracking.time
    for migration in record.migrations:
        window = [
            i
            for i, t in enumerate(time)
            if migration.time <= t < migration.time + MIGRATION_WINDOW_S
        ]
        worst, unsettled = float("nan"), 0.0
        for agent in migration.moved:
            errors = record.tracking.error.get(agent)
            if errors is None:
                continue
            values = _finite([errors[i] for i in window])
            if values:
                worst = max(values) if math.isnan(worst) else max(worst, *values)
            over = [time[i] for i in window if math.isfinite(errors[i]) and errors[i] > SETTLED_M]
            if over:
                unsettled = max(unsettled, over[-1] - migration.time)
        rows.append(
            {
                "time": migration.time,
                "agents": migration.agents,
                "moved": list(migration.moved),
                "worst_error_m": _round(worst),
                "unsettled_s": _round(unsettled, 3),
            }
        )
    return rows


def delay_stats(record: ExperimentRecord) -> dict[str, dict[str, float | None]]:
    """Return the median and p95 [ms] of each direction over every agent's samples."""
    result = {}
    for direction in ("uplink", "downlink", "round_trip"):
        values = [
            v * 1e3
            for delays in record.delays.values()
            for v in getattr(delays, direction).values
            if v is not None
        ]
        result[direction] = {
            "median_ms": _round(_quantile(values, 0.5), 2),
            "p95_ms": _round(_quantile(values, 0.95), 2),
            "samples": len(_finite(values)),
        }
    return result


def controller_stats(record: ExperimentRecord) -> dict[str, dict[str, Any]]:
    """Return each controller's mean CPU [cores], median solve [ms] and deadline misses."""
    return {
        name: {
            "agents": list(trace.agents),
            "cpu_cores_mean": _round(_mean(trace.cpu_cores.values), 3),
            "cpu_limit_cores": trace.cpu_limit_cores,
            "solve_median_ms": _round(_quantile(trace.solve_median.values, 0.5) * 1e3, 3),
            "solve_p95_ms": _round(_quantile(trace.solve_p95.values, 0.5) * 1e3, 3),
            "deadline_misses": int(max(_finite(trace.deadline_misses.values), default=0)),
        }
        for name, trace in sorted(record.controllers.items())
    }


def scheduling_ratio(record: ExperimentRecord) -> dict[str, Any]:
    """Return Fig. 5's numbers: CPU seconds per step with and without scheduling, and the ratio."""
    bench = record.scheduling_bench
    rows = {
        name: {
            "label": b.label,
            "cpu_seconds_per_step": _round(b.cpu_seconds_per_step, 5),
            "deadline_misses": b.deadline_misses,
            "steps": b.steps,
        }
        for name, b in bench.items()
    }
    ratio = float("nan")
    if "scheduled" in bench and "unscheduled" in bench:
        ratio = bench["scheduled"].cpu_seconds_per_step / bench["unscheduled"].cpu_seconds_per_step
    return {"configurations": rows, "scheduled_over_unscheduled": _round(ratio, 3)}


def summary(record: ExperimentRecord) -> dict[str, Any]:
    """Return every number the README reports for one run."""
    return {
        "tracking_rmse_per_phase": tracking_rmse_per_phase(record),
        "migrations": migration_errors(record),
        "delays": delay_stats(record),
        "controllers": controller_stats(record),
        "scheduling": scheduling_ratio(record),
    }


def _series(series: Series) -> dict[str, list[float | None]]:
    return {
        "time": list(series.time),
        "values": [v if v is not None and math.isfinite(v) else None for v in series.values],
    }


def _markers(record: ExperimentRecord) -> list[dict[str, Any]]:
    return [{"time": m.time, "label": f"-> {m.agents} agents"} for m in record.migrations]


def fig6_data(record: ExperimentRecord) -> dict[str, Any]:
    """Return Fig. 6: tracking error per UAV over time."""
    if not record.tracking.time:
        raise RecordError("Fig. 6 needs tracking samples")
    return {
        "title": "Tracking error per UAV",
        "xlabel": "mission time [s]",
        "ylabel": "distance to reference [m]",
        "series": {
            f"UAV{agent}": _series(Series(record.tracking.time, errors))
            for agent, errors in sorted(record.tracking.error.items())
        },
        "migrations": _markers(record),
        "phases": [{"start": p.start, "end": p.end, "agents": p.agents} for p in record.phases],
    }


def fig7_data(record: ExperimentRecord) -> dict[str, Any]:
    """Return Fig. 7: measured uplink, downlink and round-trip delay per agent [ms]."""
    if not record.delays:
        raise RecordError("Fig. 7 needs link delay samples")

    def scaled(series: Series) -> Series:
        return Series(series.time, [v * 1e3 if v is not None else math.nan for v in series.values])

    return {
        "title": "Measured link delays per agent",
        "xlabel": "mission time [s]",
        "ylabel": "delay [ms]",
        "panels": {
            direction: {
                f"UAV{agent}": _series(scaled(getattr(delays, direction)))
                for agent, delays in sorted(record.delays.items())
            }
            for direction in ("uplink", "downlink", "round_trip")
        },
        "migrations": _markers(record),
        "stats": delay_stats(record),
    }


def fig8_data(record: ExperimentRecord) -> dict[str, Any]:
    """Return Fig. 8: each controller's CPU use [cores] against its median solve time [ms]."""
    if not record.controllers:
        raise RecordError("Fig. 8 needs controller traces")
    points = {}
    for name, trace in sorted(record.controllers.items()):
        by_time = dict(zip(trace.solve_median.time, trace.solve_median.values, strict=True))
        pairs = [
            (cpu, by_time[t] * 1e3)
            for t, cpu in zip(trace.cpu_cores.time, trace.cpu_cores.values, strict=True)
            if t in by_time and cpu is not None and by_time[t] is not None
        ]
        points[name] = {
            "agents": len(trace.agents),
            "cpu_cores": [p[0] for p in pairs],
            "solve_ms": [p[1] for p in pairs],
            "cpu_limit_cores": trace.cpu_limit_cores,
        }
    return {
        "title": "CPU use against processing time per controller",
        "xlabel": "CPU use (container cgroup) [cores]",
        "ylabel": "median solve time [ms]",
        "controllers": points,
    }


def fig5_data(record: ExperimentRecord) -> dict[str, Any]:
    """Return Fig. 5: CPU use over time and deadline misses, with and without scheduling."""
    if not record.scheduling_bench:
        raise RecordError("Fig. 5 needs the scheduling bench")
    return {
        "title": "CPU use with and without scheduling",
        "xlabel": "bench time [s]",
        "ylabel": "CPU use, all controllers [cores]",
        "configurations": {
            name: {
                "label": b.label,
                "cpu_cores": _series(b.cpu_cores),
                "deadline_misses": b.deadline_misses,
                "cpu_seconds_per_step": _round(b.cpu_seconds_per_step, 5),
            }
            for name, b in record.scheduling_bench.items()
        },
        "ratio": scheduling_ratio(record)["scheduled_over_unscheduled"],
    }


FIGURES = {
    "fig5-scheduling": fig5_data,
    "fig6-tracking": fig6_data,
    "fig7-delays": fig7_data,
    "fig8-cpu-vs-solve": fig8_data,
}


def write_figures(record: ExperimentRecord, out: Path) -> dict[str, Any]:
    """Write every figure the record has data for (PNG + JSON) and ``numbers.json``.

    Returns the numbers, with ``figures`` naming the files written and ``missing`` the
    figures the record could not make (and why).
    """
    import matplotlib

    matplotlib.use("Agg")
    out.mkdir(parents=True, exist_ok=True)
    numbers = summary(record)
    numbers["figures"], numbers["missing"] = {}, {}
    for name, build in FIGURES.items():
        try:
            data = build(record)
        except RecordError as error:
            numbers["missing"][name] = str(error)
            continue
        (out / f"{name}.json").write_text(json.dumps(data, indent=1) + "\n", encoding="utf-8")
        _DRAW[name](data, out / f"{name}.png")
        numbers["figures"][name] = str(out / f"{name}.png")
    (out / "numbers.json").write_text(json.dumps(numbers, indent=2) + "\n", encoding="utf-8")
    return numbers


def _mark_migrations(axis: Any, markers: list[dict[str, Any]]) -> None:
    for index, marker in enumerate(markers):
        axis.axvline(
            marker["time"],
            color="black",
            linestyle="--",
            linewidth=0.8,
            label="migration" if index == 0 else None,
        )
        axis.annotate(
            marker["label"],
            (marker["time"], 1.0),
            xycoords=("data", "axes fraction"),
            fontsize="x-small",
            rotation=90,
            va="top",
            ha="right",
        )


def _plot_series(axis: Any, series: dict[str, dict[str, list[Any]]]) -> None:
    for label, data in series.items():
        values = [math.nan if v is None else v for v in data["values"]]
        axis.plot(data["time"], values, linewidth=0.9, label=label)


def _draw_fig6(data: dict[str, Any], path: Path) -> None:
    import matplotlib.pyplot as plt

    figure, axis = plt.subplots(figsize=(10, 4.5))
    for index, phase in enumerate(data["phases"]):
        axis.axvspan(phase["start"], phase["end"], alpha=0.06 * (1 + index % 2), color="grey")
    _plot_series(axis, data["series"])
    _mark_migrations(axis, data["migrations"])
    axis.set(title=data["title"], xlabel=data["xlabel"], ylabel=data["ylabel"])
    axis.legend(fontsize="x-small", ncol=4, loc="upper right")
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


def _draw_fig7(data: dict[str, Any], path: Path) -> None:
    import matplotlib.pyplot as plt

    titles = {"uplink": "uplink", "downlink": "downlink", "round_trip": "round trip"}
    figure, axes = plt.subplots(1, 3, figsize=(15, 4.5), sharey=True)
    for axis, (direction, series) in zip(axes, data["panels"].items(), strict=True):
        _plot_series(axis, series)
        _mark_migrations(axis, data["migrations"])
        stats = data["stats"][direction]
        axis.set(
            title=f"{titles[direction]}: median {stats['median_ms']} ms, p95 {stats['p95_ms']} ms",
            xlabel=data["xlabel"],
        )
    axes[0].set_ylabel(data["ylabel"])
    axes[0].legend(fontsize="x-small", ncol=2)
    figure.suptitle(data["title"])
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


def _draw_fig8(data: dict[str, Any], path: Path) -> None:
    import matplotlib.pyplot as plt

    figure, axis = plt.subplots(figsize=(7, 5))
    for name, points in data["controllers"].items():
        axis.scatter(
            points["cpu_cores"], points["solve_ms"], s=10, label=f"{name} ({points['agents']} UAVs)"
        )
    axis.set(title=data["title"], xlabel=data["xlabel"], ylabel=data["ylabel"])
    axis.legend(fontsize="x-small")
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


def _draw_fig5(data: dict[str, Any], path: Path) -> None:
    import matplotlib.pyplot as plt

    figure, (cpu, misses) = plt.subplots(1, 2, figsize=(12, 4.5))
    labels, counts = [], []
    for config in data["configurations"].values():
        series = config["cpu_cores"]
        values = [math.nan if v is None else v for v in series["values"]]
        cpu.plot(series["time"], values, label=config["label"])
        labels.append(config["label"])
        counts.append(config["deadline_misses"])
    cpu.set(title=f"{data['title']} (CPU s per step ratio {data['ratio']})")
    cpu.set(xlabel=data["xlabel"], ylabel=data["ylabel"])
    cpu.legend(fontsize="small")
    misses.bar(labels, counts, color=["tab:blue", "tab:orange"][: len(counts)])
    misses.set(title="Deadline misses", xlabel="configuration", ylabel="missed deadlines")
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


_DRAW = {
    "fig5-scheduling": _draw_fig5,
    "fig6-tracking": _draw_fig6,
    "fig7-delays": _draw_fig7,
    "fig8-cpu-vs-solve": _draw_fig8,
}

"""The demo's results: one JSON summary, the flight record (.npz) and a plot (.png)."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from cnmpc_fleet.bench.report import environment
from sim.plot import plot_record
from sim.recorder import Recorder
from sim.runner import SwarmRunner
from udp_proxy.core import Snapshot

if TYPE_CHECKING:
    from fleet_app.demo.run import DemoSettings
    from fleet_app.demo.scheduler import Handover, LocalScheduler

FAILSAFE_MODES = ("hold", "land")
ARRIVAL_TOLERANCE_M = 0.2
"""An agent this close to its target at the end of a phase has arrived."""


@dataclass(frozen=True)
class PhaseResult:
    """Every agent's distance to its target at the end of one phase."""

    phase: int
    agents: int
    mission_time: float
    errors: dict[int, float]

    @property
    def worst(self) -> float:
        """Return the largest distance to target [m]."""
        return max(self.errors.values(), default=float("nan"))


def summarise(
    settings: DemoSettings,
    runner: SwarmRunner,
    recorder: Recorder,
    proxy: Snapshot,
    scheduler: LocalScheduler,
    handovers: list[Handover],
    phases: list[PhaseResult],
    lockstep: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Write ``demo-summary.json``, ``demo-record.npz`` and ``demo.png``; return the summary.

    ``lockstep`` says how often, and how long in wall seconds, the simulation waited for the
    cloud (a busy machine shows here, not as failsafe events)."""
    out = settings.out_dir
    arrays = recorder.arrays()
    r_safe = settings.spec.nmpc.r_safe
    events = zip(
        arrays["event_time"],
        arrays["event_agent"],
        arrays["event_kind"],
        arrays["event_detail"],
        strict=True,
    )
    failsafe = [
        {"time": float(t), "agent": int(a), "change": str(d)}
        for t, a, k, d in events
        if k == "mode" and str(d).split("->")[-1] in FAILSAFE_MODES
    ]
    distances = arrays["min_distance"]
    summary: dict[str, Any] = {
        "schedule": list(settings.scenario.schedule),
        "phase_seconds": settings.scenario.phase_seconds,
        "agent_max": settings.spec.agent_max,
        "r_safe": r_safe,
        "sim_time": round(runner.time, 3),
        "min_pairwise_distance": float(np.nanmin(distances)) if distances.size else None,
        "phases": [
            {
                "phase": p.phase,
                "agents": p.agents,
                "worst_error_m": round(p.worst, 4),
                "errors_m": {str(k): round(v, 4) for k, v in sorted(p.errors.items())},
            }
            for p in phases
        ],
        "handovers": [_handover(h) for h in handovers],
        "failsafe_events": failsafe,
        "proxy": {
            "forwarded": dict(proxy.stats.forwarded),
            "dropped": {str(k): v for k, v in proxy.stats.dropped.items() if v},
            "active": {
                str(agent): [pair.controller, pair.generation]
                for agent, pair in sorted(proxy.active.items())
            },
        },
        "controllers": _controllers(scheduler),
        "lockstep": dict(
            lockstep or {"clock": "real", "waits": 0, "wall_seconds": 0.0, "timeouts": 0}
        ),
        "environment": environment(),
    }
    summary["checks"] = checks(summary, len(settings.scenario.schedule))
    record = out / "demo-record.npz"
    recorder.save(record, {}, {"summary": summary})
    plot = out / "demo.png"
    plot_record(arrays, plot, r_safe=r_safe)
    summary["files"] = {"record": str(record), "plot": str(plot)}
    path = out / "demo-summary.json"
    path.write_text(json.dumps(summary, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    summary["files"]["summary"] = str(path)
    return summary


def checks(summary: dict[str, Any], phases: int) -> dict[str, bool]:
    """What a good run shows: every phase flown and reached, no pair too close, no failsafe."""
    distance = summary["min_pairwise_distance"]
    return {
        "every_phase_flown": len(summary["phases"]) == phases == len(summary["handovers"]),
        "every_agent_arrived": all(
            p["worst_error_m"] <= ARRIVAL_TOLERANCE_M for p in summary["phases"]
        ),
        "separation_kept": distance is not None and distance >= summary["r_safe"],
        "no_failsafe": not summary["failsafe_events"],
    }


def _handover(handover: Handover) -> dict[str, Any]:
    data = asdict(handover)
    data["controllers"] = {
        name: {"agents": list(agents), "generation": generation}
        for name, (agents, generation) in handover.controllers.items()
    }
    data["migrations"] = [asdict(m) for m in handover.migrations]
    data["seconds"] = round(handover.seconds, 3)
    return data


def _controllers(scheduler: LocalScheduler) -> list[dict[str, Any]]:
    """The last status each controller process published."""
    rows = []
    for (name, generation), status in sorted(scheduler.statuses.items()):
        rows.append(
            {
                "controller": name,
                "generation": generation,
                "agents": list(status.agents),
                "solves": status.solves,
                "solve_p95_ms": round(status.solve_time_p95 * 1e3, 3),
                "solve_max_ms": round(status.solve_time_max * 1e3, 3),
                "deadline_misses": status.deadline_misses,
                "fallbacks": status.fallbacks,
            }
        )
    return rows

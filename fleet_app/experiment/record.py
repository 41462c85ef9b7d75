"""One experiment run's record: what the figures and the README numbers are computed from.

Pure data (JSON-ready), filled by the experiment's shells and read by `figures.py`. Times are
seconds on one clock for the whole run (mission time: 0 at the first assignment).

- ``tracking``: the simulator's samples, ``time`` and per agent the distance [m] between its
  position and its reference target (NaN while it has none);
- ``delays``: per agent the proxy's measured ``uplink``, ``downlink`` and ``round_trip`` [s]
  (`/uav<i>/link`), sampled over time;
- ``controllers``: per controller (name@generation) its CPU use [cores] from its container
  cgroup's usage counter and its solve times [s] (median and p95 per status message);
- ``migrations``: each change of the fleet: its time, the new agent count and the agents
  that changed controller (``from`` not null);
- ``phases``: each phase's start, end and agent count;
- ``scheduling_bench`` (Fig. 5): per configuration (``scheduled``: 3x7 at agentMax 7,
  ``unscheduled``: one 21-agent controller) the CPU use over time, CPU seconds per control
  step, deadline misses and steps.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any


class RecordError(ValueError):
    """A record that lacks what a figure needs; the message names the part."""


@dataclass
class Series:
    """Samples of one quantity over time."""

    time: list[float] = field(default_factory=list)
    values: list[float] = field(default_factory=list)

    def add(self, time: float, value: float) -> None:
        """Append one sample."""
        self.time.append(time)
        self.values.append(value)


@dataclass
class AgentDelays:
    """One agent's measured link delays [s]."""

    uplink: Series = field(default_factory=Series)
    downlink: Series = field(default_factory=Series)
    round_trip: Series = field(default_factory=Series)


@dataclass
class ControllerTrace:
    """One controller's CPU use [cores] and solve times [s] over time."""

    agents: list[int] = field(default_factory=list)
    cpu_cores: Series = field(default_factory=Series)
    solve_median: Series = field(default_factory=Series)
    solve_p95: Series = field(default_factory=Series)
    deadline_misses: Series = field(default_factory=Series)
    cpu_limit_cores: float | None = None


@dataclass
class BenchConfiguration:
    """One side of Fig. 5: a controller layout flying the same agents."""

    label: str
    controllers: int
    agents_per_controller: int
    cpu_cores: Series = field(default_factory=Series)
    cpu_seconds: float = 0.0
    steps: int = 0
    deadline_misses: int = 0

    @property
    def cpu_seconds_per_step(self) -> float:
        """Return the CPU seconds all its controllers spent per control step of the fleet."""
        return self.cpu_seconds / self.steps if self.steps else float("nan")


@dataclass
class Migration:
    """A change of the fleet: when, to how many agents, who moved (``from`` not null)."""

    time: float
    agents: int
    moved: list[int] = field(default_factory=list)


@dataclass
class Phase:
    """A stretch of the mission with one agent count."""

    start: float
    end: float
    agents: int


@dataclass
class Tracking:
    """The simulator's tracking error samples."""

    time: list[float] = field(default_factory=list)
    error: dict[int, list[float]] = field(default_factory=dict)


@dataclass
class ExperimentRecord:
    """Everything one run measured."""

    tracking: Tracking = field(default_factory=Tracking)
    delays: dict[int, AgentDelays] = field(default_factory=dict)
    controllers: dict[str, ControllerTrace] = field(default_factory=dict)
    migrations: list[Migration] = field(default_factory=list)
    phases: list[Phase] = field(default_factory=list)
    scheduling_bench: dict[str, BenchConfiguration] = field(default_factory=dict)
    settings: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """Return the record as JSON-ready data (agent ids as strings)."""
        data = asdict(self)
        data["tracking"]["error"] = {str(k): v for k, v in self.tracking.error.items()}
        data["delays"] = {str(k): v for k, v in data["delays"].items()}
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ExperimentRecord:
        """Take back `to_dict`'s data; RecordError names the part that is not a record."""
        try:
            tracking = data["tracking"]
            return cls(
                tracking=Tracking(
                    list(tracking["time"]),
                    {int(k): list(v) for k, v in tracking["error"].items()},
                ),
                delays={
                    int(k): AgentDelays(**{d: Series(**s) for d, s in v.items()})
                    for k, v in data["delays"].items()
                },
                controllers={
                    name: ControllerTrace(
                        agents=list(c["agents"]),
                        cpu_limit_cores=c.get("cpu_limit_cores"),
                        **{
                            key: Series(**c[key])
                            for key in ("cpu_cores", "solve_median", "solve_p95", "deadline_misses")
                        },
                    )
                    for name, c in data["controllers"].items()
                },
                migrations=[Migration(**m) for m in data["migrations"]],
                phases=[Phase(**p) for p in data["phases"]],
                scheduling_bench={
                    name: BenchConfiguration(
                        **{k: v for k, v in b.items() if k != "cpu_cores"},
                        cpu_cores=Series(**b["cpu_cores"]),
                    )
                    for name, b in data.get("scheduling_bench", {}).items()
                },
                settings=dict(data.get("settings", {})),
            )
        except (KeyError, TypeError, ValueError, AttributeError) as error:
            raise RecordError(f"not an experiment record: {error!r}") from error

"""What operators see: histograms with _sum/_count, rate-limited miss logs, Normal Events."""

from __future__ import annotations

from cnmpc_fleet.http.probes import histogram_lines
from cnmpc_fleet.spec.crd import fleet_crd
from cnmpc_node.stats import BUCKETS, MissReport, SolveStats
from fleet_operator.events import assignment_events
from fleet_operator.metrics import OperatorMetrics


def samples(text: str) -> dict[str, float]:
    return {
        line.rsplit(" ", 1)[0]: float(line.rsplit(" ", 1)[1])
        for line in text.splitlines()
        if line and not line.startswith("#")
    }


def test_solve_times_are_a_cumulative_histogram_with_sum_and_count() -> None:
    stats = SolveStats()
    for solve_time in (0.0015, 0.004, 0.004, 0.09, 3.0):
        stats.record(solve_time, missed_deadline=solve_time > 0.08, fallback=False)
    snap = stats.snapshot()
    text = "\n".join(
        histogram_lines(
            "cnmpc_solve_seconds",
            "h",
            'controller="c"',
            list(zip(BUCKETS, snap.bucket_counts, strict=True)),
            snap.total_seconds,
            snap.solves,
        )
    )
    values = samples(text)
    assert "# TYPE cnmpc_solve_seconds histogram" in text
    assert values['cnmpc_solve_seconds_bucket{controller="c",le="0.002"}'] == 1
    assert values['cnmpc_solve_seconds_bucket{controller="c",le="0.005"}'] == 3
    assert values['cnmpc_solve_seconds_bucket{controller="c",le="0.1"}'] == 4
    assert values['cnmpc_solve_seconds_bucket{controller="c",le="1"}'] == 4
    assert values['cnmpc_solve_seconds_bucket{controller="c",le="+Inf"}'] == 5
    assert values['cnmpc_solve_seconds_count{controller="c"}'] == 5
    assert abs(values['cnmpc_solve_seconds_sum{controller="c"}'] - 3.0995) < 1e-9
    assert snap.deadline_misses == 2


def test_deadline_misses_are_reported_at_once_then_at_most_once_a_period() -> None:
    report = MissReport(period=10.0)
    assert report.due(0.0, 0) is None  # nothing missed, nothing said
    assert report.due(1.0, 1) == 1  # the first miss is said at once
    assert report.due(2.0, 5) is None  # more within the period: held back
    assert report.due(10.9, 9) is None
    assert report.due(11.0, 9) == 8  # the next report counts everything since the last
    assert report.due(30.0, 9) is None  # no new misses: silence


def test_scaling_and_migration_are_announced_once() -> None:
    before = {"assignmentGeneration": 2, "agents": 7, "controllerCount": 1}
    after = {
        "assignmentGeneration": 3,
        "agents": 10,
        "controllerCount": 2,
        "migrations": [
            {"agent": 6, "from": "cnmpc-1", "to": "cnmpc-2"},
            {"agent": 7, "from": "cnmpc-1", "to": "cnmpc-2"},
            {"agent": 8, "from": None, "to": "cnmpc-2"},
        ],
    }
    events = assignment_events(before, after)
    assert [(e.reason, e.kind) for e in events] == [("Scaled", "Normal"), ("Migrating", "Normal")]
    assert "7 -> 10 agents on 1 -> 2 controllers" in events[0].message
    assert events[1].message.startswith("agents 6,7 cnmpc-1 -> cnmpc-2")
    assert assignment_events(after, {**after}) == []  # the same generation again: nothing


def test_operator_metrics_count_reconciles_and_failures() -> None:
    metrics = OperatorMetrics()
    metrics.record(0.02, failed=False, applied=4)
    metrics.record(3.0, failed=True)
    metrics.event()
    values = samples(metrics.render())
    assert values["fleet_operator_reconcile_seconds_count"] == 2
    assert values['fleet_operator_reconcile_seconds_bucket{le="0.05"}'] == 1
    assert values["fleet_operator_reconcile_failures_total"] == 1
    assert values["fleet_operator_objects_applied_total"] == 4
    assert values["fleet_operator_events_total"] == 1


def test_the_crd_scale_subresource_maps_replicas_to_spec_agents() -> None:
    version = fleet_crd()["spec"]["versions"][0]
    assert version["subresources"]["scale"] == {
        "specReplicasPath": ".spec.agents",
        "statusReplicasPath": ".status.agents",
    }
    assert "agents" in version["schema"]["openAPIV3Schema"]["properties"]["status"]["properties"]


def test_the_demo_says_when_the_machine_is_busy() -> None:
    from fleet_app.demo.cli import busy_hint

    assert busy_hint({"load_1min": 0.4, "cores": 2.0}) is None
    hint = busy_hint({"load_1min": 3.0, "cores": 2.0})
    assert hint is not None and "busy" in hint and "3.0 on 2 cores" in hint


class _Fleets:
    """One Fleet in memory, as the planner's Kubernetes client would return it."""

    name = "alpha"

    def __init__(self) -> None:
        self.agents = 3
        self.status = {
            "assignmentGeneration": 1,
            "controllers": [{"name": "cnmpc-1", "agents": [1, 2, 3], "generation": 1}],
        }

    def get(self) -> dict[str, object]:
        return {"metadata": {}, "spec": {"agents": self.agents}, "status": self.status}

    def set_agents(self, agents: int) -> None:
        self.agents = agents

    def set_mission_state(self, text: str) -> None:
        """The planner's annotation; not needed here."""


def test_the_planner_serves_its_counters_as_prometheus_metrics() -> None:
    from mission_planner.metrics import render
    from mission_planner.mission import Mission
    from mission_planner.node import PlannerNode
    from udp_proxy.loopback_transport import LoopbackTransport

    node = PlannerNode(LoopbackTransport(), _Fleets(), Mission())
    node.step()
    node.step()
    values = samples(render(node))
    assert values['planner_steps_total{fleet="alpha"}'] == 2
    assert values['planner_assignments_published_total{fleet="alpha"}'] == 1
    assert values['planner_agents{fleet="alpha"}'] == 3
    assert values['planner_mission_phase{fleet="alpha",phase="grounded"}'] == 1
    node.close()

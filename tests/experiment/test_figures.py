"""Figures 5-8 and the README numbers from a synthetic record whose answers are known."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from fleet_app.experiment.figures import summary, write_figures
from fleet_app.experiment.record import (
    AgentDelays,
    BenchConfiguration,
    ControllerTrace,
    ExperimentRecord,
    Migration,
    Phase,
    RecordError,
    Series,
    Tracking,
)


def synthetic() -> ExperimentRecord:
    time = [t / 10 for t in range(200)]
    steady = [0.05 for _ in time]
    bump = [0.5 if 10 <= t < 12 else 0.05 for t in time]
    joining = [math.nan if t < 10 else 0.1 for t in time]
    delays = {
        agent: AgentDelays(
            uplink=Series(time, [0.020] * 200),
            downlink=Series(time, [0.030] * 200),
            round_trip=Series(time, [0.050 + 0.001 * (i % 10) for i in range(200)]),
        )
        for agent in (1, 2)
    }
    one = ControllerTrace(
        agents=[1, 2],
        cpu_cores=Series([1.0, 2.0, 3.0], [0.2, 0.4, 0.6]),
        solve_median=Series([1.0, 2.0, 3.0], [0.002, 0.004, 0.006]),
        solve_p95=Series([1.0, 2.0, 3.0], [0.003, 0.005, 0.007]),
        deadline_misses=Series([1.0, 2.0, 3.0], [0, 0, 1]),
        cpu_limit_cores=1.2,
    )
    bench = {
        "scheduled": BenchConfiguration(
            "3x7 at agentMax 7", 3, 7, Series([0, 1], [0.9, 1.0]), cpu_seconds=30, steps=1000
        ),
        "unscheduled": BenchConfiguration(
            "1x21", 1, 21, Series([0, 1], [1.9, 2.0]), cpu_seconds=60, steps=1000, deadline_misses=7
        ),
    }
    return ExperimentRecord(
        tracking=Tracking(time, {1: steady, 2: bump, 3: joining}),
        delays=delays,
        controllers={"cnmpc-1@1": one},
        migrations=[Migration(time=10.0, agents=3, moved=[2])],
        phases=[Phase(0.0, 10.0, 2), Phase(10.0, 20.0, 3)],
        scheduling_bench=bench,
        settings={"link": "20+-10 ms"},
    )


def test_the_numbers_are_the_ones_built_into_the_record() -> None:
    numbers = summary(synthetic())
    first, second = numbers["tracking_rmse_per_phase"]
    assert first == {"agents": 2, "start": 0.0, "rmse_m": 0.05}
    expected = math.sqrt((100 * 0.05**2 + 80 * 0.05**2 + 20 * 0.5**2 + 100 * 0.1**2) / 300)
    assert second["rmse_m"] == pytest.approx(expected, abs=1e-4)
    (migration,) = numbers["migrations"]
    assert migration["worst_error_m"] == 0.5
    assert migration["unsettled_s"] == pytest.approx(1.9, abs=0.01)
    assert numbers["delays"]["uplink"]["median_ms"] == 20.0
    assert numbers["delays"]["downlink"]["p95_ms"] == 30.0
    assert 50 <= numbers["delays"]["round_trip"]["median_ms"] <= 59
    controller = numbers["controllers"]["cnmpc-1@1"]
    assert controller["cpu_cores_mean"] == 0.4 and controller["deadline_misses"] == 1
    assert numbers["scheduling"]["scheduled_over_unscheduled"] == 0.5


def test_every_figure_is_written_as_png_and_json_with_axes_and_migrations(tmp_path: Path) -> None:
    numbers = write_figures(synthetic(), tmp_path)
    assert numbers["missing"] == {}
    for name in ("fig5-scheduling", "fig6-tracking", "fig7-delays", "fig8-cpu-vs-solve"):
        png = tmp_path / f"{name}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        data = json.loads((tmp_path / f"{name}.json").read_text())
        assert data["xlabel"] and data["ylabel"] and data["title"]
    fig6 = json.loads((tmp_path / "fig6-tracking.json").read_text())
    assert fig6["migrations"] == [{"time": 10.0, "label": "-> 3 agents"}]
    assert set(fig6["series"]) == {"UAV1", "UAV2", "UAV3"}
    assert fig6["series"]["UAV3"]["values"][0] is None
    fig8 = json.loads((tmp_path / "fig8-cpu-vs-solve.json").read_text())
    assert fig8["controllers"]["cnmpc-1@1"]["solve_ms"] == [2.0, 4.0, 6.0]
    assert json.loads((tmp_path / "numbers.json").read_text())["figures"]


def test_a_record_round_trips_through_json_and_a_missing_part_is_named(tmp_path: Path) -> None:
    record = synthetic()
    again = ExperimentRecord.from_dict(json.loads(json.dumps(record.to_dict())))
    assert summary(again) == summary(record)
    again.scheduling_bench = {}
    numbers = write_figures(again, tmp_path)
    assert "scheduling bench" in numbers["missing"]["fig5-scheduling"]
    assert not (tmp_path / "fig5-scheduling.png").exists()
    with pytest.raises(RecordError, match="not an experiment record"):
        ExperimentRecord.from_dict({"tracking": {}})

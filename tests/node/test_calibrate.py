"""`fleet calibrate`'s pure fitting: agentMax from p95, Eq. 1-2 constants from a line fit."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from cnmpc_fleet.spec.model import ResourceModel
from cnmpc_node.calibrate import Sample, fit_resources, largest_agent_max, spec_fragment
from fleet_operator.resources import controller_resources


def synthetic(counts: list[int]) -> list[Sample]:
    """Solve time 2 ms + 1 ms per extra agent (p95 twice that), 100 MiB + 10 MiB per agent."""
    return [
        Sample(x, 0.002 + 0.001 * (x - 1), 2 * (0.002 + 0.001 * (x - 1)), 100.0 + 10.0 * (x - 1))
        for x in counts
    ]


def test_agent_max_is_the_largest_count_within_the_budget() -> None:
    samples = synthetic([1, 2, 4, 7, 10, 14])
    assert largest_agent_max(samples, 0.1, 0.5) == 14  # p95 at 14: 30 ms <= 50 ms
    assert largest_agent_max(samples, 0.1, 0.2) == 7  # p95 at 7: 16 ms <= 20 ms < 22 ms
    assert largest_agent_max([s for s in samples if s.agents == 1], 0.1, 0.05) == 1


def test_no_agent_max_when_even_one_agent_misses_the_budget() -> None:
    # p95 at 1 agent is 4 ms; a 1 ms budget fits no count, and 1 must not be pretended.
    assert largest_agent_max(synthetic([1, 2, 4]), 0.01, 0.1) is None


def test_fit_recovers_the_line_through_the_resource_formula() -> None:
    base = dataclasses.replace(ResourceModel(), horizon_factor=0.5)
    fitted = fit_resources(synthetic([1, 2, 4, 7, 10]), 0.1, base)
    # request in cores = median / Ts = 0.02 + 0.01 (x - 1) -> a = 0.01 * (1 - N)
    assert fitted.cpu_per_agent == pytest.approx(0.005)
    assert fitted.cpu_min == pytest.approx(0.05)  # intercept 0.02 raised to the floor
    assert fitted.mem_per_agent == pytest.approx(5.0)
    assert fitted.mem_min == 100
    # limits cover the p95 demand 2 * (0.02 + 0.01 (x - 1)) at every measured count
    for count in (1, 2, 4, 7, 10):
        limit_cores = controller_resources(count, fitted).limits.millicores / 1000
        assert limit_cores >= 2 * (0.02 + 0.01 * (count - 1)) - 1e-9
    resources = controller_resources(7, fitted)
    assert resources.requests.mebibytes == 160  # 100 + 5 * 6 / 0.5
    assert resources.requests.millicores <= resources.limits.millicores


def test_fragment_is_a_valid_spec() -> None:
    from cnmpc_fleet.spec.parse import parse_spec

    fitted = fit_resources(synthetic([1, 3, 5]), 0.1, ResourceModel())
    fragment = spec_fragment(5, fitted)
    spec = parse_spec({"agents": 10, **fragment["spec"]})
    assert spec.agent_max == 5 and spec.resources.cpu_min == fitted.cpu_min


def test_calibrate_exits_1_when_no_count_fits(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A budget of a millionth of the period: no machine fits one agent in it."""
    from fleet_app.cli.main import main

    code = main(
        [
            "calibrate",
            "--agents",
            "1",
            "--steps",
            "3",
            "--fraction",
            "0.000001",
            "--out",
            str(tmp_path),
        ]
    )
    captured = capsys.readouterr()
    assert code == 1
    assert "no agent count fits" in captured.err
    assert "agentMax" not in captured.out
    assert json.loads((tmp_path / "calibrate.json").read_text())["fragment"] is None


def test_a_scale_run_of_the_solver_benchmark_feeds_calibrate(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """agentMax from a bench report's rows of one solver and horizon, no solving."""
    from fleet_app.cli.main import main

    rows = [
        {"solver": "sqp-corridor", "horizon": 20, "agents": a, "median_ms": m, "p95_ms": p}
        for a, m, p in [(1, 1.0, 2.0), (7, 5.0, 9.0), (14, 20.0, 45.0), (21, 50.0, 90.0)]
    ]
    rows.append({"solver": "ipopt-warm", "horizon": 20, "agents": 7, "median_ms": 1, "p95_ms": 1})
    rows.append({"solver": "sqp-corridor", "horizon": 20, "agents": 28, "skipped": "too slow"})
    report = tmp_path / "bench-solver.json"
    report.write_text(json.dumps({"results": rows}))
    code = main(["calibrate", "--from-bench", str(report), "--out", str(tmp_path)])
    assert code == 0
    assert "agentMax: 14" in capsys.readouterr().out  # 45 ms <= 50 ms < 90 ms
    saved = json.loads((tmp_path / "calibrate.json").read_text())
    assert [s["agents"] for s in saved["samples"]] == [1, 7, 14, 21]
    with pytest.raises(SystemExit) as missing:
        main(["calibrate", "--from-bench", str(report), "--horizon", "40"])
    assert missing.value.code == 2
    assert "no sqp-corridor rows at horizon 40" in capsys.readouterr().err


def test_calibrate_from_a_missing_bench_report_is_one_clear_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from fleet_app.cli.main import main

    with pytest.raises(SystemExit) as raised:
        main(["calibrate", "--from-bench", str(tmp_path / "absent.json")])
    assert raised.value.code == 2 and "cannot read" in capsys.readouterr().err

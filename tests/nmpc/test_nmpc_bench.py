"""The solver benchmark runs end to end on a tiny grid and writes what it promises."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from cnmpc_node.bench_solver import render_table, run


@pytest.mark.slow
def test_a_tiny_benchmark_writes_json_and_a_plot_and_compares_with_the_baseline(
    tmp_path: Path,
) -> None:
    seen: list[tuple[int, int, str]] = []
    report = run(
        [1, 2],
        [8],
        ["ipopt", "sqp-corridor"],
        6,
        tmp_path,
        lambda done, total, label: seen.append((done, total, label)),
        budget=60.0,  # what the bench runs, not how fast: no machine turns a solve into a miss
        repeats=2,
    )
    assert seen[0][:2] == (0, 4) and seen[-1] == (4, 4, "done")
    written = json.loads((tmp_path / "bench-solver.json").read_text())
    assert written["results"] == report["results"]
    assert (tmp_path / "bench-solver.png").stat().st_size > 0
    assert {r["solver"] for r in report["results"]} == {"ipopt", "sqp-corridor"}
    for row in report["results"]:
        assert row["min_separation_m"] >= 0.8 and row["fallbacks"] == 0
        assert row["repeats"]["flights"] == 2 and row["repeats"]["identical"], row["repeats"]
    assert len(report["speedup_default_over_baseline"]) == 2
    assert render_table(report).row_count == 4


@pytest.mark.slow
def test_scenario_files_give_one_entry_per_scenario_and_solver_with_the_promised_fields(
    tmp_path: Path,
) -> None:
    from cnmpc_node.bench_scenarios import run_scenarios
    from cnmpc_node.scenario_file import load

    path = tmp_path / "stack.yaml"
    path.write_text(
        "seconds: 4\nagents:\n"
        "  - {start: [0, 0, 1], goal: [0, 0, 2]}\n"
        "  - {start: [0.02, 0, 2], goal: [0.02, 0, 1]}\n"
    )
    files = [load(path, 0.8)]
    report = run_scenarios(
        files, {"stack": ["sqp-corridor", "ipopt-warm"]}, 10, tmp_path, 1.0, 30.0
    )
    written = json.loads((tmp_path / "bench-scenarios.json").read_text())
    assert written["results"] == report["results"]
    assert (tmp_path / "bench-scenarios.png").stat().st_size > 0
    assert [(e["scenario"], e["solver"]) for e in report["results"]] == [
        ("stack", "sqp-corridor"),
        ("stack", "ipopt-warm"),
    ]
    for entry in report["results"]:
        assert set(entry["solve_ms"]) == {"median", "p95", "max"}
        assert entry["min_separation_m"] >= 0.8
        assert entry["arrival_s"] is not None and entry["arrival_s"] <= 4.0
        assert entry["deadline_misses"] >= 0 and entry["fallbacks"] == 0
        first = entry["first_solve"]
        assert first["steps"][:3] == [0, 5, 10] and len(first["wall_ms"]) == len(first["steps"])
        assert entry["first_solve_ms"] == pytest.approx(np.median(first["wall_ms"]))
        assert entry["first_over_steady_p95_cpu"] == pytest.approx(
            np.median(first["cpu_ms"]) / entry["cpu_ms"]["p95"]
        )
    (comparison,) = report["comparisons"]
    assert comparison["baseline"] == "ipopt-warm" and comparison["p95_speedup"] > 0


def test_an_unreachable_arrival_is_null(tmp_path: Path) -> None:
    """One second is too short to swap 3 m: arrival_s stays null, nothing else breaks."""
    from cnmpc_node.bench_scenarios import bench_file
    from cnmpc_node.scenario_file import load

    path = tmp_path / "far.yaml"
    path.write_text("seconds: 0.5\nagents:\n  - {start: [0, 0, 1], goal: [3, 0, 1]}\n")
    entry = bench_file(load(path, 0.8), "sqp-corridor", 10, 1.0, 30.0)
    assert entry["arrival_s"] is None and entry["steps"] == 5


def test_a_bad_scenario_file_is_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from fleet_app.cli.main import main

    path = tmp_path / "bad.yaml"
    path.write_text("agents: [{start: [0, 0, 1], goal: [0, 0]}]\n")
    with pytest.raises(SystemExit) as raised:
        main(["bench", "solver", "--scenario", str(path), "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert raised.value.code == 2 and "bad: agents[0].goal" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "bench-scenarios.json").exists()


def test_max_agents_leaves_a_baseline_out_and_late_safe_adds_the_deployed_mode(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from fleet_app.cli.main import main

    small, large = tmp_path / "two.yaml", tmp_path / "three.yaml"
    small.write_text(
        "seconds: 0.3\nagents: [{start: [0, 0, 1], goal: [0, 0.3, 1]},"
        " {start: [2, 0, 1], goal: [2, 0.3, 1]}]\n"
    )
    large.write_text(
        "seconds: 0.3\nagents: [{start: [0, 0, 1], goal: [0, 0.3, 1]},"
        " {start: [2, 0, 1], goal: [2, 0.3, 1]}, {start: [4, 0, 1], goal: [4, 0.3, 1]}]\n"
    )
    argv = ["bench", "solver", "--scenario", str(small), str(large), "--horizon", "8"]
    argv += ["--repeats", "2", "--solvers", "sqp-corridor,ipopt-warm"]
    argv += ["--max-agents", "ipopt-warm=2"]
    assert main([*argv, "--late-safe", "--out", str(tmp_path)]) == 0
    report = json.loads((tmp_path / "bench-scenarios.json").read_text())
    ran = [(e["scenario"], e["solver"], e["mode"]) for e in report["results"]]
    assert ran == [
        ("two", "sqp-corridor", "lockstep"),
        ("two", "ipopt-warm", "lockstep"),
        ("two", "sqp-corridor", "late-safe"),
        ("three", "sqp-corridor", "lockstep"),
        ("three", "sqp-corridor", "late-safe"),
    ]
    assert any("ipopt-warm only on files with at most 2 agents" in n for n in report["notes"])
    assert [c["baseline"] for c in report["comparisons"]] == ["ipopt-warm"]
    assert report["repeats"] == 2
    flown = [
        (e["mode"], e["repeats"]["flights"], e["repeats"]["identical"]) for e in report["results"]
    ]
    twice, once = ("lockstep", 2, True), ("late-safe", 1, True)
    assert flown == [twice, twice, once, twice, once], (
        "lockstep runs are the same flight twice; late-safe runs depend on time, flown once"
    )
    assert all(e["min_separation_m"] >= e["r_safe_m"] for e in report["results"])
    with pytest.raises(SystemExit) as raised:
        main([*argv[:-1], "nothing=2", "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert raised.value.code == 2 and "SOLVER=N" in err

"""The solver benchmark runs end to end on a tiny grid and writes what it promises."""

from __future__ import annotations

import json
from pathlib import Path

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
    )
    assert seen[0][:2] == (0, 4) and seen[-1] == (4, 4, "done")
    written = json.loads((tmp_path / "bench-solver.json").read_text())
    assert written["results"] == report["results"]
    assert (tmp_path / "bench-solver.png").stat().st_size > 0
    assert {r["solver"] for r in report["results"]} == {"ipopt", "sqp-corridor"}
    for row in report["results"]:
        assert row["min_separation_m"] >= 0.8 and row["fallbacks"] == 0
    assert len(report["speedup_default_over_baseline"]) == 2
    assert render_table(report).row_count == 4

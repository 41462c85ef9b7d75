"""The Fig. 5 bench for real: controllers in cgroups at Eq. 1's limits, CPU from the cgroups."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from cnmpc_fleet.spec.model import ResourceModel
from cnmpc_node.calibrate_limits import CGROUP_V1_CPU, CGROUP_V2
from fleet_app.experiment.scheduling_bench import Layout, run_bench

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(os.geteuid() != 0, reason="needs root to make cgroups"),
]


def test_each_layout_is_measured_from_its_cgroups_and_they_are_removed_after() -> None:
    root = Path(CGROUP_V1_CPU if CGROUP_V1_CPU.exists() else CGROUP_V2)
    others = {p.name for p in root.iterdir()}  # other runs' groups on this shared machine
    layouts = (Layout("scheduled", "2 x 1", (1, 1)), Layout("unscheduled", "1 x 2", (2,)))
    lines: list[str] = []
    bench = run_bench(ResourceModel(), steps=10, horizon=10, progress=lines.append, layouts=layouts)
    assert set(bench) == {"scheduled", "unscheduled"}
    for configuration in bench.values():
        assert configuration.cpu_seconds > 0 and configuration.steps == 10
        assert configuration.cpu_cores.values and min(configuration.cpu_cores.values) >= 0
    assert bench["scheduled"].controllers == 2 and len(lines) == 2
    left = [p for p in root.iterdir() if p.name.startswith("fleet-kubepods-")]
    assert not [p for p in left if p.name not in others]

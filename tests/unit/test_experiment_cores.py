"""The experiment's summary says whether this machine has the cores its Fleet's limits need."""

from __future__ import annotations

import pytest

from cnmpc_fleet.spec.parse import parse_spec
from fleet_app.experiment.cores import cores_lines, fleet_limit_cores, migration_cores

# deploy/local-cluster/values-local.yaml's constants (Eq. 1b: 0.62 / 0.74 / 0.66 cores for a
# controller of 4 / 7 / 5 agents at the default horizon)
RESOURCES = {"cpuMin": 0.1, "cpuPerAgent": 0.02, "cpuMax": 0.5, "memMin": 192, "memMax": 512}
MODEL = parse_spec({"agents": 10, "resources": RESOURCES}).resources


def test_limits_per_phase_and_during_each_migration_in_flight_order() -> None:
    assert fleet_limit_cores(7, 7, MODEL) == pytest.approx(0.74)
    assert fleet_limit_cores(10, 7, MODEL) == pytest.approx(2 * 0.66)
    check = migration_cores([4, 7, 10], 7, MODEL, 2)
    phases = check["phases"]
    assert [p["agents"] for p in phases] == [4, 7, 10]
    assert phases[0]["during_migration_cores"] is None and phases[0]["fits"]
    assert phases[1]["during_migration_cores"] == pytest.approx(0.62 + 0.74)
    assert phases[2]["during_migration_cores"] == pytest.approx(0.74 + 1.32)
    assert not phases[2]["fits"] and not check["fits"]
    assert migration_cores([4, 7, 10], 7, MODEL, 4)["fits"]


def test_the_lines_say_plainly_which_migration_needs_more_than_the_machine() -> None:
    lines = cores_lines(migration_cores([4, 7, 10], 7, MODEL, 2), 7)
    assert lines[0] == "4 agents at agentMax 7: limits 0.62 cores (2 cores here: fits)"
    assert "1.36 during the migration from 4" in lines[1] and lines[1].endswith("fits)")
    assert "2.06 during the migration from 7" in lines[2]
    assert lines[2].endswith("(2 cores here: MORE than this machine has)")

"""`fleet bench pod-limits`' pure parts: the counts, the one-controller Fleet, the cores check."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from fleet_app.experiment import pod_limits as bench

RESOURCES = {"cpuMin": 0.1, "cpuPerAgent": 0.02, "cpuMax": 0.5, "memMin": 192, "memMax": 512}


def test_counts_are_parsed_or_refused_clearly() -> None:
    assert bench.parse_counts("1,4, 7") == [1, 4, 7]
    for bad in ("", "a", "0", "71", "1,,x"):
        with pytest.raises(SystemExit, match="--agents"):
            bench.parse_counts(bad)


def test_each_count_is_one_controller_on_the_real_node() -> None:
    fleet = json.loads(bench.fleet_manifest("ns", 7, RESOURCES))
    assert fleet["spec"]["agents"] == fleet["spec"]["agentMax"] == 7
    assert fleet["spec"]["pods"]["nodeSelector"] == "cnmpc-fleet.io/node=real"
    assert fleet["spec"]["resources"] == RESOURCES


def test_the_cores_check_says_when_a_migration_needs_more_than_the_machine() -> None:
    # Eq. 1b at N = 0.5: 0.5 + 0.02 * (x - 1) / 0.5 per controller.
    assert bench.limits_of_fleet(4, 7, RESOURCES) == pytest.approx(0.62)
    assert bench.limits_of_fleet(10, 7, RESOURCES) == pytest.approx(2 * 0.66)
    lines = bench.cores_check([10, 4, 7], 7, RESOURCES, 2)
    assert lines[0].startswith("4 agents at agentMax 7: limits 0.62 cores") and "fits" in lines[0]
    assert "1.36 during the migration from 4" in lines[1] and "fits" in lines[1]
    assert "2.06 during the migration from 7" in lines[2]
    assert "MORE than this machine has" in lines[2]


def test_the_resources_come_from_calibrates_fragment_or_values_local(tmp_path: Path) -> None:
    import yaml

    from cnmpc_fleet.spec.parse import parse_spec
    from cnmpc_node.calibrate import spec_fragment

    fitted = parse_spec(
        {"agents": 7, "resources": {**RESOURCES, "cpuPerAgent": 0.0278, "cpuMax": 0.738}}
    )
    fragment = tmp_path / "fragment.yaml"
    fragment.write_text(yaml.safe_dump(spec_fragment(7, fitted.resources)))
    assert bench._resources(fragment)["cpuMax"] == 0.738
    assert bench._resources(None) == bench.local_resources()
    assert bench.local_resources()["cpuMax"] == 0.5, "values-local.yaml's Eq. 1-2 constants"
    empty = tmp_path / "empty.yaml"
    empty.write_text("spec: {}\n")
    with pytest.raises(SystemExit, match="no `resources:` mapping"):
        bench._resources(empty)

"""Scenario files: what a user writes is read back exactly, and bad files say what is wrong."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cnmpc_node.scenario_file import (
    DEFAULT_SECONDS,
    FAMILIES,
    SIZES,
    ScenarioError,
    dump,
    families,
    load,
)

R_SAFE = 0.8
SHIPPED = Path(__file__).resolve().parents[2] / "cnmpc_node" / "scenarios"


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "mine.yaml"
    path.write_text(text)
    return path


def test_a_minimal_file_gets_the_defaults_and_its_stem_as_name(tmp_path: Path) -> None:
    path = _write(
        tmp_path,
        "agents:\n  - {start: [0, 0, 1], goal: [0, 0, 2]}\n"
        "  - {start: [0, 0, 2], goal: [0, 0, 1]}\n",
    )
    scenario = load(path, R_SAFE)
    assert scenario.scenario.name == "mine"
    assert scenario.seconds == DEFAULT_SECONDS and scenario.delay == 0.0
    assert np.array_equal(scenario.scenario.start, [[0, 0, 1], [0, 0, 2]])
    assert np.array_equal(scenario.scenario.goals, [[0, 0, 2], [0, 0, 1]])


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("agents: []\n", "non-empty list"),
        ("- 1\n", "expected a mapping"),
        ("agents: [{start: [0, 0], goal: [0, 0, 1]}]\n", r"agents\[0\].start: expected a list"),
        ("agents: [{start: [0, 0, 1], goal: [0, 0, .nan]}]\n", r"agents\[0\].goal"),
        ("agents: [{start: [0, 0, 1]}]\n", "exactly 'start' and 'goal'"),
        (
            "agents: [{start: [0, 0, 1], goal: [5, 0, 1]},"
            " {start: [0, 0.5, 1], goal: [0, 3, 1]}]\n",
            r"agents\[0\] and agents\[1\] start 0.500 m apart, closer than rSafe",
        ),
        ("seconds: 0\nagents: [{start: [0, 0, 1], goal: [1, 0, 1]}]\n", "seconds: must be > 0"),
        ("delay: -1\nagents: [{start: [0, 0, 1], goal: [1, 0, 1]}]\n", "delay: must be >= 0"),
        ("speed: 3\nagents: [{start: [0, 0, 1], goal: [1, 0, 1]}]\n", "unknown field"),
        ("agents: [{start: [0, 0, 1], goal: [1, 0, 1]}\n", "not valid YAML"),
    ],
)
def test_bad_files_name_the_file_and_the_field(tmp_path: Path, text: str, message: str) -> None:
    with pytest.raises(ScenarioError, match=message) as raised:
        load(_write(tmp_path, text), R_SAFE)
    assert "mine" in str(raised.value)


def test_a_missing_file_is_a_scenario_error(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match="cannot read"):
        load(tmp_path / "absent.yaml", R_SAFE)


def test_every_family_round_trips_through_its_yaml(tmp_path: Path) -> None:
    for scenario in families(sizes=(4,)):
        path = tmp_path / "x.yaml"
        path.write_text(dump(scenario))
        back = load(path, R_SAFE)
        assert back.scenario.name == scenario.scenario.name
        assert np.allclose(back.scenario.start, scenario.scenario.start, atol=5e-4)
        assert np.allclose(back.scenario.goals, scenario.scenario.goals, atol=5e-4)


def test_the_shipped_files_are_the_generated_families_and_all_valid() -> None:
    shipped = {path.stem for path in SHIPPED.glob("*.yaml")}
    generated = {s.scenario.name for s in families()}
    assert shipped == generated and len(shipped) == len(FAMILIES) * len(SIZES)
    for path in SHIPPED.glob("*.yaml"):
        assert load(path, R_SAFE).scenario.agents in SIZES

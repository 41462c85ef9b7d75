"""The `fleet plan` contract: JSON shape, paper cases, --from, and one-line errors with exit 2."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import jsonschema
import pytest
import yaml

PLAN_SCHEMA: dict[str, Any] = {
    "type": "object",
    "required": ["controllers", "migrations"],
    "additionalProperties": False,
    "properties": {
        "controllers": {
            "type": "array",
            "items": {
                "type": "object",
                "required": ["name", "agents", "resources"],
                "additionalProperties": False,
                "properties": {
                    "name": {"type": "string"},
                    "agents": {"type": "array", "items": {"type": "integer"}},
                    "resources": {
                        "type": "object",
                        "required": ["requests", "limits"],
                        "additionalProperties": False,
                        "properties": {
                            key: {
                                "type": "object",
                                "required": ["cpu", "memory"],
                                "additionalProperties": False,
                                "properties": {
                                    "cpu": {"type": "string", "pattern": "^[0-9]+m$"},
                                    "memory": {"type": "string", "pattern": "^[0-9]+Mi$"},
                                },
                            }
                            for key in ("requests", "limits")
                        },
                    },
                },
            },
        },
        "migrations": {
            "type": "array",
            "items": {
                "type": "object",
                "required": ["agent", "from", "to"],
                "additionalProperties": False,
                "properties": {
                    "agent": {"type": "integer"},
                    "from": {"type": ["string", "null"]},
                    "to": {"type": "string"},
                },
            },
        },
    },
}


def fleet(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "fleet_app.cli.main", *args],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )


def plan(*args: str) -> dict[str, Any]:
    result = fleet("plan", *args)
    assert result.returncode == 0, result.stderr
    document = json.loads(result.stdout)
    jsonschema.validate(document, PLAN_SCHEMA)
    return document  # type: ignore[no-any-return]


@pytest.mark.parametrize(
    ("agents", "agent_max", "sizes"),
    [
        ("10", "8", [5, 5]),
        ("15", "8", [8, 7]),
        ("21", "8", [7, 7, 7]),
        ("4", "7", [4]),
        ("7", "7", [7]),
        ("10", "7", [5, 5]),
    ],
)
def test_paper_cases(agents: str, agent_max: str, sizes: list[int]) -> None:
    document = plan("--agents", agents, "--agent-max", agent_max)
    assert [len(c["agents"]) for c in document["controllers"]] == sizes


def test_from_previous_plan_reports_minimal_migrations(tmp_path: Path) -> None:
    previous = tmp_path / "seven.json"
    previous.write_text(json.dumps(plan("--agents", "7", "--agent-max", "7")))
    document = plan("--agents", "10", "--agent-max", "7", "--from", str(previous))
    moved = [m for m in document["migrations"] if m["from"] is not None]
    assert moved == [
        {"agent": 6, "from": "cnmpc-1", "to": "cnmpc-2"},
        {"agent": 7, "from": "cnmpc-1", "to": "cnmpc-2"},
    ]


def test_spec_file_and_flags_set_resource_parameters(tmp_path: Path) -> None:
    manifest = tmp_path / "fleet.yaml"
    manifest.write_text(
        yaml.safe_dump(
            {
                "apiVersion": "cnmpc.io/v1alpha1",
                "kind": "Fleet",
                "metadata": {"name": "x"},
                "spec": {
                    "agents": 3,
                    "agentMax": 7,
                    "resources": {"cpuPerAgent": 1, "horizonFactor": 0.5, "cpuMin": 1, "cpuMax": 2},
                },
            }
        )
    )
    document = plan("--spec", str(manifest))
    assert document["controllers"][0]["resources"]["requests"]["cpu"] == "5000m"
    overridden = plan("--spec", str(manifest), "--resources-horizon-factor", "0", "--agents", "2")
    assert overridden["controllers"][0]["resources"]["requests"]["cpu"] == "2000m"


def test_yaml_and_table_formats() -> None:
    as_yaml = fleet("plan", "--agents", "15", "--agent-max", "8", "--format", "yaml")
    assert yaml.safe_load(as_yaml.stdout)["controllers"][1]["name"] == "cnmpc-2"
    table = fleet("plan", "--agents", "15", "--agent-max", "8", "--format", "table")
    assert "cnmpc-2" in table.stdout and "9-15" in table.stdout


def test_zero_agents_plans_nothing() -> None:
    assert plan("--agents", "0") == {"controllers": [], "migrations": []}


@pytest.mark.parametrize(
    ("args", "mentions"),
    [
        (["--agents", "-3"], "agents"),
        (["--agents", "2.5"], "agents"),
        (["--agents", "ten"], "agents"),
        (["--agents", "4", "--agent-max", "0"], "agentMax"),
        (["--agents", "4", "--resources-horizon-factor", "1"], "resources.horizonFactor"),
        (["--agents", "4", "--format", "xml"], "format"),
        (["--agent-max", "7"], "agents"),
        (["--agents", "4", "--spec", "/nonexistent/fleet.yaml"], "fleet.yaml"),
    ],
)
def test_bad_input_is_one_line_exit_2_and_no_stdout(args: list[str], mentions: str) -> None:
    result = fleet("plan", *args)
    assert result.returncode == 2
    assert result.stdout == ""
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and mentions in lines[0], result.stderr


@pytest.mark.parametrize(
    "content",
    [
        "spec: [unclosed",
        "apiVersion: cnmpc.io/v1alpha1\nkind: Fleet\nspec:\n  agents: 3\n  agentMax: -1\n",
        "apiVersion: cnmpc.io/v1alpha1\nkind: Deployment\nspec: {}\n",
        "just a string",
    ],
)
def test_malformed_spec_file(tmp_path: Path, content: str) -> None:
    manifest = tmp_path / "bad.yaml"
    manifest.write_text(content)
    result = fleet("plan", "--spec", str(manifest))
    assert result.returncode == 2 and result.stdout == ""
    assert len(result.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize(
    "content",
    [
        "not json",
        '{"controllers": 3}',
        '{"controllers": [{"name": "cnmpc-1"}]}',
        '{"controllers": [{"name": "a", "agents": [1]}, {"name": "b", "agents": [1]}]}',
    ],
)
def test_malformed_previous_plan(tmp_path: Path, content: str) -> None:
    previous = tmp_path / "prev.json"
    previous.write_text(content)
    result = fleet("plan", "--agents", "3", "--from", str(previous))
    assert result.returncode == 2 and result.stdout == ""
    assert "previous" in result.stderr or "--from" in result.stderr

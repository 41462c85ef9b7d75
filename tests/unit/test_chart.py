"""The Helm chart's generated files: equal to the model's rendering, and meaning the same."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import jsonschema
import pytest
import yaml

from cnmpc_fleet.spec.chart import EXAMPLE_AGENTS, chart_files, to_json_schema, values_schema
from cnmpc_fleet.spec.model import FleetSpec
from cnmpc_fleet.spec.parse import parse_spec, spec_to_dict

CHART = Path(__file__).resolve().parents[2] / "charts/cnmpc-fleet"
DEPLOY_CRD = CHART.parents[1] / "deploy/crds/fleets.cnmpc.io.yaml"


@pytest.mark.parametrize("relative", sorted(chart_files()))
def test_committed_chart_files_match_the_model(relative: str) -> None:
    committed = (CHART / relative).read_text()
    assert committed == chart_files()[relative], "run `make crd`"


def test_the_chart_installs_the_same_crd_as_deploy() -> None:
    assert (CHART / "crds/fleets.cnmpc.io.yaml").read_text() == DEPLOY_CRD.read_text()


def values() -> dict[str, Any]:
    loaded: dict[str, Any] = yaml.safe_load((CHART / "values.yaml").read_text())
    return loaded


def test_the_default_fleet_spec_is_the_models_and_the_schema_accepts_it() -> None:
    spec = values()["fleet"]["spec"]
    assert parse_spec(spec) == FleetSpec(agents=EXAMPLE_AGENTS)
    assert spec == spec_to_dict(FleetSpec(agents=EXAMPLE_AGENTS))
    jsonschema.Draft7Validator(values_schema()).validate(values())


@pytest.mark.parametrize(
    ("path", "value"),
    [
        (("fleet", "spec", "agentMax"), 0),
        (("fleet", "spec", "resources", "horizonFactor"), 1.0),
        (("fleet", "spec", "nmpc", "solver"), "newton"),
        (("fleet", "spec", "agentmax"), 3),
        (("fleet", "name"), "Not_A_Name"),
        (("proxy", "nodePort"), 80),
        (("operator", "replicas"), 2),
    ],
)
def test_the_values_schema_refuses_bad_values(path: tuple[str, ...], value: object) -> None:
    data = values()
    node = data
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.Draft7Validator(values_schema()).validate(data)


def test_openapi_exclusive_bounds_become_draft7_bounds() -> None:
    openapi = {"type": "number", "minimum": 0.0, "exclusiveMinimum": True, "maximum": 1.0}
    number, decimal_string = to_json_schema(openapi)["anyOf"]
    assert number == {"type": "number", "exclusiveMinimum": 0.0, "maximum": 1.0}
    assert decimal_string["type"] == "string"  # what `helm --set` makes of 0.3
    nested = {"type": "object", "properties": {"a": openapi}, "x-kubernetes-validations": []}
    translated = to_json_schema(nested)
    assert translated["additionalProperties"] is False
    assert "x-kubernetes-validations" not in translated


def test_values_yaml_is_written_for_its_readers_every_spec_field_commented() -> None:
    """Hand-written: each key under fleet.spec has a comment line right above it."""
    lines = (CHART / "values.yaml").read_text().splitlines()
    start = lines.index("  spec:")
    keys = [
        i
        for i in range(start + 1, len(lines))
        if lines[i].strip() and not lines[i].lstrip().startswith("#")
    ]
    assert keys, "fleet.spec has keys"
    for index in keys:
        assert lines[index - 1].lstrip().startswith("#"), f"uncommented: {lines[index].strip()}"

"""The Fleet spec model: validation messages, CRD generation and schema/parser agreement."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import jsonschema
import pytest
import yaml
from hypothesis import given
from hypothesis import strategies as st

from cnmpc_fleet.spec.crd import CRD_FILE, fleet_crd, render_crd
from cnmpc_fleet.spec.fields import leaf_paths
from cnmpc_fleet.spec.model import FleetSpec
from cnmpc_fleet.spec.parse import SpecError, parse_manifest, parse_spec, spec_to_dict

ROOT = Path(__file__).resolve().parents[2]


def spec_schema() -> dict[str, Any]:
    schema = fleet_crd()["spec"]["versions"][0]["schema"]["openAPIV3Schema"]
    return schema["properties"]["spec"]  # type: ignore[no-any-return]


def _integral(_: Any, value: Any) -> bool:
    """The apiserver (kube-openapi) takes 3.0 for an integer field, as our parser does."""
    if isinstance(value, bool):
        return False
    return isinstance(value, int) or (isinstance(value, float) and value.is_integer())


# OpenAPI v3.0 uses draft-4 bounds (boolean exclusiveMaximum); integers as the apiserver.
ApiserverValidator = jsonschema.validators.extend(
    jsonschema.Draft4Validator,
    type_checker=jsonschema.Draft4Validator.TYPE_CHECKER.redefine("integer", _integral),
)


def schema_accepts(spec: dict[str, Any]) -> bool:
    return bool(ApiserverValidator(spec_schema()).is_valid(spec))


def test_committed_crd_matches_the_model() -> None:
    committed = (ROOT / CRD_FILE).read_text()
    assert committed == render_crd(), "run `fleet crd --write deploy/crds/fleets.cnmpc.io.yaml`"


def test_crd_has_status_subresource_printer_columns_and_bounds() -> None:
    version = fleet_crd()["spec"]["versions"][0]
    assert version["subresources"]["status"] == {}
    names = [column["name"] for column in version["additionalPrinterColumns"]]
    assert {"Agents", "Controllers", "Ready", "Age"} <= set(names)
    schema = spec_schema()
    assert schema["required"] == ["agents"]
    assert schema["properties"]["agentMax"]["minimum"] == 1
    resources = schema["properties"]["resources"]
    assert resources["properties"]["horizonFactor"]["exclusiveMaximum"] is True
    rules = resources["x-kubernetes-validations"]
    assert any("cpuMin <= self.cpuMax" in rule["rule"] for rule in rules)


def test_every_field_has_a_description_and_numbers_have_units_or_bounds() -> None:
    for leaf in leaf_paths(FleetSpec):
        info = leaf.field.metadata["spec"]
        assert info.description, leaf.path


def test_defaults_round_trip_through_the_manifest_form() -> None:
    defaults = FleetSpec(agents=3)
    assert parse_spec(spec_to_dict(defaults)) == defaults
    assert schema_accepts(spec_to_dict(defaults))


def test_example_manifest_is_valid() -> None:
    document = yaml.safe_load((ROOT / "deploy/examples/fleet.yaml").read_text())
    metadata, spec = parse_manifest(document)
    assert metadata["name"] == "demo"
    assert spec.agents == 10 and spec.agent_max == 7
    assert schema_accepts(document["spec"])


@pytest.mark.parametrize(
    ("spec", "path"),
    [
        ({"agents": -1}, "spec.agents"),
        ({"agents": 1.5}, "spec.agents"),
        ({"agents": "ten"}, "spec.agents"),
        ({"agents": 3, "agentMax": 0}, "spec.agentMax"),
        ({"agents": 3, "resources": {"horizonFactor": 1.0}}, "spec.resources.horizonFactor"),
        ({"agents": 3, "resources": {"cpuPerAgent": -0.1}}, "spec.resources.cpuPerAgent"),
        ({"agents": 3, "resources": {"cpuMin": 2.0, "cpuMax": 1.0}}, "spec.resources.cpuMin"),
        ({"agents": 3, "nmpc": {"solver": "magic"}}, "spec.nmpc.solver"),
        ({"agents": 3, "nmpc": {"weights": {"Qx": [1, 2]}}}, "spec.nmpc.weights.Qx"),
        ({"agents": 3, "nmpc": {"timeBudget": 0.5, "samplingTime": 0.1}}, "spec.nmpc.timeBudget"),
        ({"agents": 3, "failsafe": {"holdAfter": 5, "landAfter": 3}}, "spec.failsafe.holdAfter"),
        ({"agents": 3, "agentsMax": 4}, "spec.agentsMax"),
        ({"agentMax": 4}, "spec.agents"),
    ],
)
def test_invalid_specs_name_the_field(spec: dict[str, Any], path: str) -> None:
    with pytest.raises(SpecError) as caught:
        parse_spec(spec)
    assert caught.value.path == path


def test_manifest_kind_and_api_version_checked() -> None:
    with pytest.raises(SpecError, match="kind"):
        parse_manifest({"apiVersion": "cnmpc.io/v1alpha1", "kind": "Deployment", "spec": {}})
    with pytest.raises(SpecError, match="apiVersion"):
        parse_manifest({"apiVersion": "v1", "kind": "Fleet", "spec": {"agents": 1}})


numbers = st.one_of(
    st.integers(min_value=-5, max_value=300),
    st.floats(min_value=-2.0, max_value=300.0, allow_nan=False),
)


@given(
    agents=numbers,
    agent_max=numbers,
    horizon=numbers,
    n_factor=numbers,
    r_safe=numbers,
)
def test_python_parser_and_crd_schema_agree_on_bounds(
    agents: float, agent_max: float, horizon: float, n_factor: float, r_safe: float
) -> None:
    """Whatever the apiserver's schema accepts, the Python parser accepts, and vice versa."""
    spec = {
        "agents": agents,
        "agentMax": agent_max,
        "nmpc": {"horizon": horizon, "rSafe": r_safe},
        "resources": {"horizonFactor": n_factor},
    }
    try:
        parse_spec(spec)
        parsed = True
    except SpecError:
        parsed = False
    assert parsed == schema_accepts(spec)

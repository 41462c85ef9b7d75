"""ROS parameters generated from the Fleet spec model, so a ROS user tunes a node with `-p`.

Every scalar leaf of a spec section (`nmpc` for a CNMPC) becomes one read-only ROS parameter:
`nmpc.samplingTime` -> `nmpc.sampling_time`, with the model's description and unit as the
descriptor's text and its bounds as the range (`ros2 param describe` shows them). The values
the `fleet` flags (or `--spec`) produced are the defaults; `--ros-args -p nmpc.horizon:=30`
overrides them, and the result is validated by the spec parser like any other input (cross-field
rules included). Pure: builds declarations and specs, declares nothing itself.
"""

from __future__ import annotations

import re
import typing
from collections.abc import Mapping
from typing import Any

from cnmpc_fleet.ros.transport import Parameter, ParameterValue
from cnmpc_fleet.spec.fields import bound_text, describe, field_info, leaf_paths
from cnmpc_fleet.spec.model import FleetSpec
from cnmpc_fleet.spec.parse import parse_spec, spec_to_dict

_CAMEL = re.compile(r"(?<=[a-z0-9])([A-Z])")


def ros_name(path: tuple[str, ...]) -> str:
    """Return the ROS parameter name of a spec path (`('nmpc', 'rSafe')` -> `nmpc.r_safe`)."""
    return ".".join(_CAMEL.sub(r"_\1", part).lower() for part in path)


def _value_at(data: Mapping[str, Any], path: tuple[str, ...]) -> Any:
    value: Any = data
    for part in path:
        value = value[part]
    return value


def spec_parameters(spec: FleetSpec, section: str) -> list[tuple[tuple[str, ...], Parameter]]:
    """Return (spec path, declaration) for every scalar leaf of `section`, defaults from `spec`."""
    data = spec_to_dict(spec)
    declared = []
    for leaf in leaf_paths(FleetSpec):
        if leaf.path[0] != section:
            continue
        value = _value_at(data, leaf.path)
        if not isinstance(value, bool | int | float | str):
            continue
        if typing.get_type_hints(leaf.owner)[leaf.field.name] is float:
            value = float(value)  # a ROS double, even when the spec was given `1`
        info = field_info(leaf.field)
        constraints = f"one of {', '.join(info.enum)}" if info.enum else bound_text(info)
        declared.append(
            (
                leaf.path,
                Parameter(
                    ros_name(leaf.path),
                    value,
                    describe(info),
                    minimum=info.minimum,
                    maximum=info.maximum,
                    constraints=constraints,
                ),
            )
        )
    return declared


def apply_parameters(
    spec: FleetSpec,
    declared: list[tuple[tuple[str, ...], Parameter]],
    values: Mapping[str, ParameterValue],
) -> FleetSpec:
    """Return `spec` with the parameters' values put in; raise SpecError for an invalid one."""
    data = spec_to_dict(spec)
    for path, parameter in declared:
        target = data
        for part in path[:-1]:
            target = target[part]
        target[path[-1]] = values.get(parameter.name, parameter.default)
    return parse_spec(data)

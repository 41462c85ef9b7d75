"""Typed spec fields: one declaration drives the OpenAPI schema, validation and CLI flags.

A spec section is a frozen dataclass whose fields are declared with :func:`spec_field`.
The metadata (description, unit, bounds, enum, JSON name) is read by
:mod:`cnmpc_fleet.spec.schema` to build the CRD's OpenAPI v3 schema and by
:mod:`cnmpc_fleet.spec.parse` to validate user input with messages that name the field.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any


@dataclass(frozen=True)
class FieldInfo:
    """Everything the schema and the validator need to know about one spec field."""

    description: str
    unit: str | None = None
    minimum: float | None = None
    maximum: float | None = None
    exclusive_minimum: bool = False
    exclusive_maximum: bool = False
    enum: tuple[str, ...] | None = None
    min_items: int | None = None
    max_items: int | None = None
    item_minimum: float | None = None
    pattern: str | None = None
    json_name: str | None = None
    required: bool = False
    scale: bool = False
    """the field the CRD's scale subresource sets (``kubectl scale fleet --replicas``)"""


@dataclass(frozen=True)
class CrossFieldRule:
    """A rule between sibling fields, enforced in Python and as a CEL rule in the CRD."""

    cel: str
    message: str
    check: Callable[[Any], bool]
    field_path: str


def spec_field(
    default: Any,
    description: str,
    **info: Any,
) -> Any:
    """Declare a spec field with a default and schema metadata (see :class:`FieldInfo`)."""
    metadata = {"spec": FieldInfo(description=description, **info)}
    if dataclasses.is_dataclass(default) and not isinstance(default, type):
        return field(default_factory=lambda: default, metadata=metadata)
    return field(default=default, metadata=metadata)


def field_info(f: dataclasses.Field[Any]) -> FieldInfo:
    """Return the :class:`FieldInfo` attached to a dataclass field."""
    info = f.metadata.get("spec")
    if not isinstance(info, FieldInfo):
        raise TypeError(f"field {f.name!r} was not declared with spec_field()")
    return info


def json_name(f: dataclasses.Field[Any]) -> str:
    """Return the camelCase name a field has in YAML/JSON manifests."""
    info = field_info(f)
    return info.json_name or snake_to_camel(f.name)


def snake_to_camel(name: str) -> str:
    """Convert ``agent_max`` to ``agentMax``."""
    head, *rest = name.split("_")
    return head + "".join(part[:1].upper() + part[1:] for part in rest)


def camel_to_kebab(name: str) -> str:
    """Convert ``samplingTime`` to ``sampling-time`` (single capitals like ``N`` stay)."""
    if len(name) == 1:
        return name
    return re.sub(r"(?<=[a-z0-9])([A-Z])", r"-\1", name).lower()


def describe(info: FieldInfo) -> str:
    """Return the field description with its unit, as shown in the CRD and CLI help."""
    return f"{info.description} [{info.unit}]" if info.unit else info.description


def bound_text(info: FieldInfo) -> str:
    """Return a human description of a numeric range, e.g. ``>= 0 and < 1``."""
    parts: list[str] = []
    if info.minimum is not None:
        parts.append(f"{'>' if info.exclusive_minimum else '>='} {format_number(info.minimum)}")
    if info.maximum is not None:
        parts.append(f"{'<' if info.exclusive_maximum else '<='} {format_number(info.maximum)}")
    return " and ".join(parts)


def format_number(value: float) -> str:
    """Format a number without a trailing ``.0``."""
    return str(int(value)) if float(value).is_integer() else str(value)


@dataclass(frozen=True)
class Leaf:
    """A scalar or array field of the spec, with its JSON path and the section declaring it."""

    path: tuple[str, ...]
    owner: type
    field: dataclasses.Field[Any]


def leaf_paths(cls: type, prefix: Sequence[str] = ()) -> list[Leaf]:
    """List every scalar or array leaf of a spec section, depth first."""
    leaves: list[Leaf] = []
    for f in dataclasses.fields(cls):
        path = (*prefix, json_name(f))
        default = default_of(f)
        if dataclasses.is_dataclass(default):
            leaves.extend(leaf_paths(type(default), path))
        else:
            leaves.append(Leaf(path, cls, f))
    return leaves


def default_of(f: dataclasses.Field[Any]) -> Any:
    """Return a field's default value (calling its factory if it has one)."""
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    raise TypeError(f"spec field {f.name!r} has no default")

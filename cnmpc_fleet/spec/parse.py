"""Validate user input against the spec model, with errors that name the offending field."""

from __future__ import annotations

import dataclasses
import math
import re
import typing
from collections.abc import Mapping
from typing import Any, TypeVar

from cnmpc_fleet.contracts import API_GROUP, API_VERSION, KIND
from cnmpc_fleet.spec.fields import (
    FieldInfo,
    bound_text,
    default_of,
    field_info,
    json_name,
)
from cnmpc_fleet.spec.model import CROSS_FIELD_RULES, FleetSpec

T = TypeVar("T")


class SpecError(ValueError):
    """A spec value is invalid; ``path`` is the dotted JSON path of the field."""

    def __init__(self, path: str, problem: str) -> None:
        super().__init__(f"{path}: {problem}")
        self.path = path
        self.problem = problem


def parse_spec(data: Mapping[str, Any] | None) -> FleetSpec:
    """Build a :class:`FleetSpec` from a manifest's ``spec`` mapping; missing fields default."""
    return parse_section(FleetSpec, data or {}, "spec")


def parse_section(cls: type[T], data: Any, path: str) -> T:
    """Parse one dataclass section, rejecting unknown keys and out-of-range values."""
    if not isinstance(data, Mapping):
        raise SpecError(path, f"must be a mapping (got {type(data).__name__})")
    fields = {json_name(f): f for f in dataclasses.fields(typing.cast(Any, cls))}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise SpecError(f"{path}.{unknown[0]}", f"unknown field (known: {', '.join(fields)})")
    hints = typing.get_type_hints(cls)
    values: dict[str, Any] = {}
    for name, f in fields.items():
        info = field_info(f)
        if name not in data:
            if info.required and path == "spec":
                raise SpecError(f"{path}.{name}", "is required")
            values[f.name] = default_of(f)
            continue
        values[f.name] = parse_value(hints[f.name], info, data[name], f"{path}.{name}")
    section = cls(**values)
    _check_cross_rules(section, path)
    return section


def parse_value(kind: Any, info: FieldInfo, raw: Any, path: str) -> Any:
    """Parse and range-check one field value."""
    if dataclasses.is_dataclass(kind):
        return parse_section(typing.cast(type, kind), raw, path)
    if typing.get_origin(kind) is tuple:
        return _parse_array(info, raw, path)
    if kind is bool:
        if not isinstance(raw, bool):
            raise SpecError(path, f"must be true or false (got {raw!r})")
        return raw
    if kind is str:
        return _parse_string(info, raw, path)
    number = _parse_number(kind, raw, path)
    _check_bounds(info, number, path)
    return number


def _parse_string(info: FieldInfo, raw: Any, path: str) -> str:
    if not isinstance(raw, str):
        raise SpecError(path, f"must be a string (got {raw!r})")
    if info.enum is not None and raw not in info.enum:
        raise SpecError(path, f"must be one of {', '.join(info.enum)} (got {raw!r})")
    if info.pattern is not None and not re.search(info.pattern, raw):
        raise SpecError(path, f"must match {info.pattern} (got {raw!r})")
    return raw


def _parse_number(kind: Any, raw: Any, path: str) -> int | float:
    if isinstance(raw, bool) or not isinstance(raw, int | float):
        expected = "an integer" if kind is int else "a number"
        raise SpecError(path, f"must be {expected} (got {raw!r})")
    if kind is int:
        if isinstance(raw, float) and not raw.is_integer():
            raise SpecError(path, f"must be an integer (got {raw!r})")
        return int(raw)
    if not math.isfinite(raw):
        raise SpecError(path, f"must be finite (got {raw!r})")
    return float(raw)


def _check_bounds(info: FieldInfo, value: float, path: str) -> None:
    low_fails = info.minimum is not None and (
        value <= info.minimum if info.exclusive_minimum else value < info.minimum
    )
    high_fails = info.maximum is not None and (
        value >= info.maximum if info.exclusive_maximum else value > info.maximum
    )
    if low_fails or high_fails:
        raise SpecError(path, f"must be {bound_text(info)} (got {value!r})")


def _parse_array(info: FieldInfo, raw: Any, path: str) -> tuple[float, ...]:
    if not isinstance(raw, list | tuple):
        raise SpecError(path, f"must be a list of numbers (got {raw!r})")
    if (info.min_items is not None and len(raw) < info.min_items) or (
        info.max_items is not None and len(raw) > info.max_items
    ):
        raise SpecError(path, f"must have {info.min_items} entries (got {len(raw)})")
    values = tuple(float(_parse_number(float, item, f"{path}[{i}]")) for i, item in enumerate(raw))
    for i, value in enumerate(values):
        if info.item_minimum is not None and value < info.item_minimum:
            raise SpecError(f"{path}[{i}]", f"must be >= {info.item_minimum} (got {value})")
    return values


def _check_cross_rules(section: Any, path: str) -> None:
    for rule in CROSS_FIELD_RULES.get(type(section), ()):
        if not rule.check(section):
            raise SpecError(f"{path}.{rule.field_path}", rule.message)


def spec_to_dict(section: Any) -> dict[str, Any]:
    """Render a spec section with its manifest (camelCase) field names."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(section):
        value = getattr(section, f.name)
        if dataclasses.is_dataclass(value):
            out[json_name(f)] = spec_to_dict(value)
        elif isinstance(value, tuple):
            out[json_name(f)] = list(value)
        else:
            out[json_name(f)] = value
    return out


def parse_manifest(doc: Any) -> tuple[dict[str, Any], FleetSpec]:
    """Validate a whole Fleet manifest and return its metadata and spec."""
    if not isinstance(doc, Mapping):
        raise SpecError("manifest", "must be a YAML mapping with apiVersion, kind and spec")
    if doc.get("kind") != KIND:
        raise SpecError("kind", f"must be {KIND} (got {doc.get('kind')!r})")
    expected_api = f"{API_GROUP}/{API_VERSION}"
    if doc.get("apiVersion") != expected_api:
        raise SpecError("apiVersion", f"must be {expected_api} (got {doc.get('apiVersion')!r})")
    metadata = doc.get("metadata") or {}
    if not isinstance(metadata, Mapping):
        raise SpecError("metadata", "must be a mapping")
    return dict(metadata), parse_spec(doc.get("spec"))

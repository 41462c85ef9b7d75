"""CLI flags generated from the Fleet spec model, so every field has one flag and one default."""

from __future__ import annotations

import argparse
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from cnmpc_fleet.contracts import spec_flag
from cnmpc_fleet.spec.fields import default_of, describe, field_info, leaf_paths
from cnmpc_fleet.spec.model import FleetSpec
from cnmpc_fleet.spec.parse import SpecError, parse_manifest, parse_spec

_DEST_PREFIX = "spec__"


def add_spec_arguments(parser: argparse.ArgumentParser, sections: tuple[str, ...]) -> None:
    """Add ``--spec FILE`` and one flag per spec leaf field (lists are comma-separated).

    ``sections`` names the top-level spec fields (JSON names, e.g. ``agentMax``, ``nmpc``)
    the command acts on: only those get flags, so no command accepts a flag it ignores.
    ``--spec`` still reads, and validates, the whole manifest.
    """
    parser.add_argument(
        "--spec",
        type=Path,
        metavar="FLEET.yaml",
        help="a Fleet manifest whose spec provides the defaults",
    )
    group = parser.add_argument_group("fleet spec fields (override --spec)")
    for leaf in leaf_paths(FleetSpec):
        path, f = leaf.path, leaf.field
        if path[0] not in sections:
            continue
        default = default_of(f)
        shown = ",".join(str(v) for v in default) if isinstance(default, tuple) else default
        group.add_argument(
            spec_flag(path),
            dest=_DEST_PREFIX + "__".join(path),
            metavar=path[-1].upper() if len(path[-1]) > 1 else path[-1],
            default=None,
            help=f"{describe(field_info(f))} (default: {shown})",
        )


def spec_from_args(args: argparse.Namespace, fixed: Mapping[str, Any] | None = None) -> FleetSpec:
    """Build the spec: model defaults, the ``--spec`` manifest, explicit flags, then ``fixed``."""
    data: dict[str, Any] = load_spec_file(args.spec) if args.spec else {}
    data.update(fixed or {})
    hints = _leaf_kinds()
    for dest, raw in vars(args).items():
        if not dest.startswith(_DEST_PREFIX) or raw is None:
            continue
        path = tuple(dest.removeprefix(_DEST_PREFIX).split("__"))
        _set_path(data, path, _convert(hints[path], raw, ".".join(("spec", *path))))
    return parse_spec(data)


def load_spec_file(path: Path) -> dict[str, Any]:
    """Read a Fleet manifest and return its ``spec`` as a plain mapping (validated)."""
    try:
        document = yaml.safe_load(path.read_text())
    except OSError as error:
        raise SpecError(str(path), f"cannot read: {error.strerror}") from error
    except yaml.YAMLError as error:
        raise SpecError(str(path), f"not valid YAML ({_first_line(error)})") from error
    parse_manifest(document)
    spec = document.get("spec") or {}
    return dict(spec) if isinstance(spec, Mapping) else {}


def _first_line(error: Exception) -> str:
    return " ".join(str(error).split())


def _leaf_kinds() -> dict[tuple[str, ...], Any]:
    return {
        leaf.path: typing.get_type_hints(leaf.owner)[leaf.field.name]
        for leaf in leaf_paths(FleetSpec)
    }


def _convert(kind: Any, raw: str, path: str) -> Any:
    if typing.get_origin(kind) is tuple:
        return [_number(part.strip(), path) for part in raw.split(",")]
    if kind is int or kind is float:
        return _number(raw, path)
    if kind is bool:
        return raw.lower() in {"1", "true", "yes"}
    return raw


def _number(raw: str, path: str) -> int | float:
    try:
        return int(raw)
    except ValueError:
        pass
    try:
        return float(raw)
    except ValueError:
        raise SpecError(path, f"must be a number (got {raw!r})") from None


def _set_path(data: dict[str, Any], path: tuple[str, ...], value: Any) -> None:
    node = data
    for part in path[:-1]:
        child = node.get(part)
        if not isinstance(child, dict):
            child = {}
            node[part] = child
        node = child
    node[path[-1]] = value


def section_given(args: argparse.Namespace, section: str) -> bool:
    """True when ``--spec`` or a flag of spec section ``section`` (``resources``) set a value."""
    prefix = f"{_DEST_PREFIX}{section}__"
    return args.spec is not None or any(
        dest.startswith(prefix) and value is not None for dest, value in vars(args).items()
    )

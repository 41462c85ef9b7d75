"""Encode and decode message dataclasses as classic CDR (XCDR1) with compiled struct layouts.

The bytes rmw_fastrtps_cpp's type support reads and writes (rclpy's `serialize_message` /
`deserialize_message`; `tests/ros/test_ros_wire.py` checks every message type both ways), about
twenty times faster than building rclpy message objects field by field: a message is flattened
once per class into *segments*, runs of fixed-size fields packed by one `struct.Struct` and the
variable-length fields (strings, sequences) between them. CDR aligns every primitive to its size
relative to the start of the payload, so a run's padding depends on where it starts; each run
keeps one Struct per start offset modulo 8 (built when first needed). Objects are rebuilt by one
generated constructor expression per class, so decoding a nav_msgs/Odometry is one pass without
per-field Python calls. The rclpy transport publishes these bytes and takes them raw.

Pure: no DDS import.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from dataclasses import dataclass, field
from operator import attrgetter
from typing import Any, TypeVar

from cnmpc_fleet.ros.schema import FieldSpec, fields_of, per_class

M = TypeVar("M")

CDR_LE_HEADER = b"\x00\x01\x00\x00"
HEADER_SIZE = len(CDR_LE_HEADER)
MAX_ALIGN = 8
_UINT32 = struct.Struct("<I")
_CODES = {
    "bool": "?",
    "int8": "b",
    "uint8": "B",
    "int16": "h",
    "uint16": "H",
    "int32": "i",
    "uint32": "I",
    "int64": "q",
    "uint64": "Q",
    "float32": "f",
    "float64": "d",
}


class CdrError(ValueError):
    """A message that cannot be encoded, or bytes that are not a CDR payload of the type."""


def _padding(position: int, alignment: int) -> int:
    return -position % alignment


@dataclass
class _FixedRun:
    """Consecutive fixed-size fields: scalars and fixed arrays of non-string primitives."""

    primitives: list[str] = field(default_factory=list)
    lengths: list[int | None] = field(default_factory=list)
    paths: list[str] = field(default_factory=list)
    _structs: dict[int, struct.Struct] = field(default_factory=dict)

    def layout(self, position: int) -> struct.Struct:
        """Return the Struct of this run starting at payload offset `position` (mod 8)."""
        start = position % MAX_ALIGN
        found = self._structs.get(start)
        if found is None:
            at, fmt = start, "<"
            for primitive, length in zip(self.primitives, self.lengths, strict=True):
                size = struct.calcsize(_CODES[primitive])
                pad = _padding(at, min(size, MAX_ALIGN))
                count = 1 if length is None else length
                fmt += "x" * pad + _CODES[primitive] * count
                at += pad + size * count
            found = self._structs[start] = struct.Struct(fmt)
        return found

    def chunks(self) -> list[_Chunk]:
        """Group the fields into getters: one per run of scalars, one per array."""
        grouped: list[_Chunk] = []
        scalars: list[str] = []
        for path, length in zip(self.paths, self.lengths, strict=True):
            if length is None:
                scalars.append(path)
                continue
            if scalars:
                grouped.append(_Chunk(_tuple_getter(scalars), None, ""))
                scalars = []
            grouped.append(_Chunk(attrgetter(path), length, path))
        if scalars:
            grouped.append(_Chunk(_tuple_getter(scalars), None, ""))
        return grouped


@dataclass(frozen=True)
class _Chunk:
    """Read the values of some fields of a run: a tuple of scalars, or one fixed array."""

    get: Callable[[Any], Any]
    length: int | None
    path: str


def _tuple_getter(paths: list[str]) -> Callable[[Any], tuple[Any, ...]]:
    getter = attrgetter(*paths)
    if len(paths) == 1:
        return lambda msg: (getter(msg),)
    return getter


@dataclass(frozen=True)
class _Variable:
    """One variable-length field: a string, a string array, or a sequence."""

    path: str
    primitive: str | None
    message: type[Any] | None
    length: int | None
    sequence: bool


_Segment = _FixedRun | _Variable


@dataclass
class _Layout:
    """The compiled layout of one message class."""

    cls: type[Any]
    segments: list[_Segment]
    encoders: list[Any]
    build: Callable[[list[Any]], Any]
    nested_paths: list[str]
    nested_types: tuple[type[Any], ...]

    def check_nested(self, msg: object) -> None:
        """Refuse a nested message of the wrong class (a Vector3 where a Point belongs)."""
        if not self.nested_paths:
            return
        found = attrgetter(*self.nested_paths)(msg)
        values = found if len(self.nested_paths) > 1 else (found,)
        if tuple(map(type, values)) == self.nested_types:
            return
        for path, value, cls in zip(self.nested_paths, values, self.nested_types, strict=True):
            if type(value) is not cls:
                raise CdrError(
                    f"{self.cls.__name__}.{path} must be {cls.__name__}, got {type(value).__name__}"
                )


def _is_fixed(spec: FieldSpec) -> bool:
    return spec.primitive is not None and spec.primitive != "string" and not spec.sequence


def _flatten(cls: type[Any], prefix: str, segments: list[_Segment]) -> str:
    """Append `cls`'s fields to `segments`; return the constructor expression over `v`."""
    arguments = []
    for spec in fields_of(cls):
        path = f"{prefix}{spec.name}"
        if spec.message is not None and not spec.sequence:
            arguments.append(_flatten(spec.message, f"{path}.", segments))
            continue
        if _is_fixed(spec):
            assert spec.primitive is not None
            if not segments or not isinstance(segments[-1], _FixedRun):
                segments.append(_FixedRun())
            run = segments[-1]
            assert isinstance(run, _FixedRun)
            index = sum(1 if n is None else n for s in segments for n in _lengths(s))
            run.primitives.append(spec.primitive)
            run.lengths.append(spec.length)
            run.paths.append(path)
            arguments.append(
                f"v[{index}]" if spec.length is None else f"list(v[{index}:{index + spec.length}])"
            )
            continue
        index = sum(1 if n is None else n for s in segments for n in _lengths(s))
        segments.append(_Variable(path, spec.primitive, spec.message, spec.length, spec.sequence))
        arguments.append(f"v[{index}]")
    return f"{_name(cls)}({', '.join(arguments)})"


def _lengths(segment: _Segment) -> list[int | None]:
    """The value slots a segment fills: one per scalar or array element, one per variable."""
    return segment.lengths if isinstance(segment, _FixedRun) else [None]


def _name(cls: type[Any]) -> str:
    return f"_{cls.__module__.replace('.', '_')}_{cls.__qualname__.replace('.', '_')}"


def _nested(cls: type[Any], prefix: str = "") -> list[tuple[str, type[Any]]]:
    """List (path, class) of every nested (non-sequence) message field, depth first."""
    found = []
    for spec in fields_of(cls):
        if spec.message is not None and not spec.sequence:
            path = f"{prefix}{spec.name}"
            found.append((path, spec.message))
            found.extend(_nested(spec.message, f"{path}."))
    return found


@per_class
def layout_of(cls: type[Any]) -> _Layout:
    """Compile (once) the CDR layout and the constructor of message class `cls`."""
    segments: list[_Segment] = []
    expression = _flatten(cls, "", segments)
    nested = _nested(cls)
    classes = {_name(c): c for c in [cls, *(c for _, c in nested)]}
    namespace: dict[str, Any] = {"__builtins__": {"list": list}, **classes}
    # The expression is built from field names and our own class names only, never from data.
    build = eval(f"lambda v: {expression}", namespace)
    encoders = [s.chunks() if isinstance(s, _FixedRun) else attrgetter(s.path) for s in segments]
    paths = [path for path, _ in nested]
    return _Layout(cls, segments, encoders, build, paths, tuple(c for _, c in nested))


# --- encoding ---------------------------------------------------------------------------


def encode(msg: object) -> bytes:
    """Serialise `msg` as XCDR1 little endian with its encapsulation header.

    No trailing padding: the length is what rmw_fastrtps_cpp's serializer produces.
    """
    parts = [CDR_LE_HEADER]
    try:
        _encode_into(msg, 0, parts)
    except (struct.error, TypeError, AttributeError, UnicodeError) as error:
        raise CdrError(f"cannot encode {type(msg).__name__}: {error}") from error
    return b"".join(parts)


def _encode_into(msg: object, position: int, parts: list[bytes]) -> int:
    found = layout_of(type(msg))
    found.check_nested(msg)
    for segment, encoder in zip(found.segments, found.encoders, strict=True):
        if isinstance(segment, _FixedRun):
            layout = segment.layout(position)
            parts.append(layout.pack(*_flat_values(msg, encoder)))
            position += layout.size
        else:
            position = _encode_variable(segment, encoder(msg), position, parts)
    return position


def _flat_values(msg: object, chunks: list[_Chunk]) -> list[Any]:
    values: list[Any] = []
    for chunk in chunks:
        got = chunk.get(msg)
        if chunk.length is not None and len(got) != chunk.length:
            raise CdrError(
                f"{type(msg).__name__}.{chunk.path} needs exactly {chunk.length} elements, "
                f"got {len(got)}"
            )
        values.extend(got)
    return values


def _encode_variable(segment: _Variable, value: Any, position: int, parts: list[bytes]) -> int:
    if segment.length is not None:
        if len(value) != segment.length:
            raise CdrError(
                f"{segment.path} needs exactly {segment.length} elements, got {len(value)}"
            )
        items = value
    elif segment.sequence:
        items = value
        position = _put(parts, position, 4, _UINT32.pack(len(items)))
    else:
        return _put_string(parts, position, value)
    if segment.message is not None:
        for item in items:
            position = _encode_into(item, position, parts)
        return position
    assert segment.primitive is not None
    if segment.primitive == "string":
        for item in items:
            position = _put_string(parts, position, item)
        return position
    if not items:
        return position
    code = _CODES[segment.primitive]
    size = struct.calcsize(code)
    return _put(parts, position, min(size, MAX_ALIGN), struct.pack(f"<{len(items)}{code}", *items))


def _put(parts: list[bytes], position: int, alignment: int, data: bytes) -> int:
    pad = _padding(position, alignment)
    if pad:
        parts.append(b"\0" * pad)
    parts.append(data)
    return position + pad + len(data)


def _put_string(parts: list[bytes], position: int, text: str) -> int:
    if not isinstance(text, str):
        raise CdrError(f"expected a string, got {type(text).__name__}")
    raw = text.encode("utf-8")
    return _put(parts, position, 4, _UINT32.pack(len(raw) + 1) + raw + b"\0")


# --- decoding ---------------------------------------------------------------------------


def decode(data: bytes, cls: type[M]) -> M:
    """Deserialise a CDR payload (with its 4-byte encapsulation header) into `cls`."""
    if data[:2] not in (b"\x00\x00", b"\x00\x01"):
        raise CdrError(f"not a classic CDR (XCDR1) payload: header {data[:4].hex(' ')}")
    if data[1:2] != b"\x01":
        raise CdrError("big-endian CDR payloads are not supported")
    view = memoryview(data)[HEADER_SIZE:]
    try:
        msg, _ = _decode_at(view, 0, cls)
    except (struct.error, UnicodeError, IndexError) as error:
        raise CdrError(f"cannot decode {cls.__name__}: {error}") from error
    return msg  # type: ignore[no-any-return]


def _decode_at(view: memoryview, position: int, cls: type[Any]) -> tuple[Any, int]:
    found = layout_of(cls)
    values: list[Any] = []
    for segment in found.segments:
        if isinstance(segment, _FixedRun):
            layout = segment.layout(position)
            values.extend(layout.unpack_from(view, position))
            position += layout.size
        else:
            value, position = _decode_variable(segment, view, position)
            values.append(value)
    return found.build(values), position


def _decode_variable(segment: _Variable, view: memoryview, position: int) -> tuple[Any, int]:
    if segment.length is None and not segment.sequence:
        return _get_string(view, position)
    count = segment.length
    if count is None:
        position += _padding(position, 4)
        (count,) = _UINT32.unpack_from(view, position)
        position += 4
    if segment.message is not None:
        items = []
        for _ in range(count):
            item, position = _decode_at(view, position, segment.message)
            items.append(item)
        return items, position
    assert segment.primitive is not None
    if segment.primitive == "string":
        texts = []
        for _ in range(count):
            text, position = _get_string(view, position)
            texts.append(text)
        return texts, position
    if not count:
        return [], position
    code = _CODES[segment.primitive]
    size = struct.calcsize(code)
    position += _padding(position, min(size, MAX_ALIGN))
    if position + size * count > len(view):
        raise CdrError(f"{segment.path}: {count} elements run past the end of the payload")
    values = list(struct.unpack_from(f"<{count}{code}", view, position))
    return values, position + size * count


def _get_string(view: memoryview, position: int) -> tuple[str, int]:
    position += _padding(position, 4)
    (length,) = _UINT32.unpack_from(view, position)
    start = position + 4
    end = start + length
    if length < 1 or end > len(view) or view[end - 1] != 0:
        raise CdrError(f"a string at offset {position} has a bad length or no terminating NUL")
    return bytes(view[start : end - 1]).decode("utf-8"), end

"""Derive cyclonedds IDL mirrors of the message dataclasses and convert between the two.

ROS 2 (rmw_cyclonedds_cpp) puts messages on the wire as *final* structs in classic CDR (XCDR1,
encapsulation `CDR_LE` = `00 01 00 00`), under type names `pkg::msg::dds_::Name_`. The mirrors
are generated from the dataclass layout (`schema.fields_of`), marked `final` explicitly rather
than relying on cyclonedds' default, and always serialised as XCDR1. The mirrors give the DDS
topics their types; samples themselves are encoded by the faster `cdr` module, and `encode` /
`decode` here (the binding's own serialiser) are the reference `cdr` is tested against.
Only the DDS backend and the tests import this module; node logic keeps using the dataclasses.
"""

from __future__ import annotations

from typing import Any, TypeVar

from cyclonedds.idl import IdlStruct, make_idl_struct
from cyclonedds.idl import types as idl
from cyclonedds.idl.annotations import final

from cnmpc_fleet.ros.naming import dds_type
from cnmpc_fleet.ros.schema import fields_of, per_class, ros_type_of

M = TypeVar("M")

CDR_LE_HEADER = b"\x00\x01\x00\x00"
# cyclonedds builds array/sequence types by subscripting classes mypy cannot see as generic.
_array: Any = idl.array
_sequence: Any = idl.sequence

_IDL_PRIMITIVES: dict[str, Any] = {
    "bool": bool,
    "string": str,
    "int8": idl.int8,
    "uint8": idl.uint8,
    "int16": idl.int16,
    "uint16": idl.uint16,
    "int32": idl.int32,
    "uint32": idl.uint32,
    "int64": idl.int64,
    "uint64": idl.uint64,
    "float32": idl.float32,
    "float64": idl.float64,
}


@per_class
def mirror_of(cls: type[Any]) -> type[IdlStruct]:
    """Build (once) the final IDL struct with the ROS DDS type name of message class `cls`."""
    fields: dict[str, Any] = {}
    for spec in fields_of(cls):
        if spec.message is not None:
            base: Any = mirror_of(spec.message)
        else:
            assert spec.primitive is not None
            base = _IDL_PRIMITIVES[spec.primitive]
        if spec.length is not None:
            fields[spec.name] = _array[base, spec.length]
        elif spec.sequence:
            fields[spec.name] = _sequence[base]
        else:
            fields[spec.name] = base
    name = dds_type(ros_type_of(cls))
    return final(make_idl_struct(f"{cls.__name__}Idl", name, fields))


def to_mirror(msg: object) -> IdlStruct:
    """Copy a message dataclass into its IDL mirror, checking types and fixed array lengths."""
    cls = type(msg)
    values: dict[str, Any] = {}
    for spec in fields_of(cls):
        value = getattr(msg, spec.name)
        where = f"{cls.__name__}.{spec.name}"
        if spec.message is not None:
            if spec.sequence:
                values[spec.name] = [to_mirror(_expect(v, spec.message, where)) for v in value]
            else:
                values[spec.name] = to_mirror(_expect(value, spec.message, where))
        elif spec.length is not None or spec.sequence:
            items = list(value)
            if spec.length is not None and len(items) != spec.length:
                raise ValueError(f"{where} needs exactly {spec.length} elements, got {len(items)}")
            values[spec.name] = items
        else:
            values[spec.name] = value
    return mirror_of(cls)(**values)


def from_mirror(sample: Any, cls: type[M]) -> M:
    """Copy an IDL mirror sample back into a fresh message dataclass of type `cls`."""
    values: dict[str, Any] = {}
    for spec in fields_of(cls):
        value = getattr(sample, spec.name)
        if spec.message is not None:
            if spec.sequence:
                values[spec.name] = [from_mirror(item, spec.message) for item in value]
            else:
                values[spec.name] = from_mirror(value, spec.message)
        elif spec.length is not None or spec.sequence:
            values[spec.name] = list(value)
        else:
            values[spec.name] = value
    return cls(**values)


def encode(msg: object) -> bytes:
    """Serialise `msg` as the binding's `DataWriter.write` would: XCDR1, little endian, 4-padded."""
    data = to_mirror(msg).serialize(use_version_2=False)
    return data.ljust((len(data) + 3) & ~3, b"\0")


def decode(data: bytes, cls: type[M]) -> M:
    """Deserialise a CDR payload (with its 4-byte encapsulation header) into `cls`."""
    if data[:2] not in (b"\x00\x00", b"\x00\x01"):
        raise ValueError(f"not a classic CDR (XCDR1) payload: header {data[:4].hex(' ')}")
    return from_mirror(mirror_of(cls).deserialize(data), cls)


def _expect(value: object, cls: type[Any], where: str) -> object:
    """Refuse a nested value of the wrong message type with a message naming the field."""
    if type(value) is not cls:
        raise TypeError(f"{where} must be {cls.__name__}, got {type(value).__name__}")
    return value

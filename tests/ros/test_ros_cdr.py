"""Check the fast CDR codec against the binding's own serialiser, byte for byte.

`cdr` is what the DDS backend writes and reads; `dds_types.encode` / `decode` walk the
cyclonedds IDL mirrors field by field, as `DataWriter.write` does. Messages are drawn from the
field layout itself (`schema.fields_of`), so every message class is covered with strings of
every length (the alignment of what follows a string depends on it) and extreme values.
"""

from __future__ import annotations

import math
from typing import Any

import pytest
import ros_samples
from hypothesis import given, settings
from hypothesis import strategies as st

from cnmpc_fleet.ros import cdr, dds_types
from cnmpc_fleet.ros import fleet_msgs as fm
from cnmpc_fleet.ros import msgs as m
from cnmpc_fleet.ros.schema import FieldSpec, fields_of

_INTEGER_BITS = {"int8": 8, "int16": 16, "int32": 32, "int64": 64}
_TEXT = st.text(st.characters(codec="utf-8", exclude_characters="\0"), max_size=13)


def _primitive(name: str) -> st.SearchStrategy[Any]:
    if name == "bool":
        return st.booleans()
    if name == "string":
        return _TEXT
    if name in ("float32", "float64"):
        width = 32 if name == "float32" else 64
        return st.floats(allow_nan=False, width=width)
    if name.startswith("uint"):
        return st.integers(0, 2 ** int(name[4:]) - 1)
    bits = _INTEGER_BITS[name]
    return st.integers(-(2 ** (bits - 1)), 2 ** (bits - 1) - 1)


def _field(spec: FieldSpec) -> st.SearchStrategy[Any]:
    base = messages(spec.message) if spec.message is not None else _primitive(str(spec.primitive))
    if spec.length is not None:
        return st.lists(base, min_size=spec.length, max_size=spec.length)
    if spec.sequence:
        return st.lists(base, max_size=3)
    return base


def messages(cls: type[Any]) -> st.SearchStrategy[Any]:
    """Draw instances of message class `cls`, every field from its ROS type's whole range."""
    fields = {spec.name: st.deferred(lambda s=spec: _field(s)) for spec in fields_of(cls)}
    return st.builds(cls, **fields)


CLASSES = sorted({type(make()) for make in ros_samples.ALL.values()}, key=lambda c: c.__name__)


@pytest.mark.parametrize("cls", CLASSES, ids=[c.__name__ for c in CLASSES])
@settings(max_examples=80, deadline=None)
@given(data=st.data())
def test_bytes_equal_the_binding_serialiser_and_decode_back(cls: type[Any], data: Any) -> None:
    msg = data.draw(messages(cls))
    ours = cdr.encode(msg)
    assert ours == dds_types.encode(msg)
    assert cdr.decode(ours, cls) == msg
    assert dds_types.decode(ours, cls) == msg


def test_nan_and_infinities_survive() -> None:
    cmd = fm.AttitudeThrustCommand(roll=math.nan, pitch=math.inf, yaw_rate=-math.inf)
    back = cdr.decode(cdr.encode(cmd), fm.AttitudeThrustCommand)
    assert math.isnan(back.roll) and back.pitch == math.inf and back.yaw_rate == -math.inf


@pytest.mark.parametrize(
    ("msg", "reason"),
    [
        (m.UInt32(data=-1), "cannot encode UInt32"),
        (m.UInt32(data=2**32), "cannot encode UInt32"),
        (m.Point(x="1"), "cannot encode Point"),  # type: ignore[arg-type]
        (m.String(data=b"bytes"), "expected a string"),  # type: ignore[arg-type]
        (fm.ControllerAssignment(agents=[1, -2]), "cannot encode ControllerAssignment"),
    ],
)
def test_values_outside_their_ros_type_are_refused(msg: object, reason: str) -> None:
    with pytest.raises(cdr.CdrError, match=reason):
        cdr.encode(msg)


def test_every_truncation_is_refused_with_cdr_error() -> None:
    data = cdr.encode(ros_samples.assignment())
    for end in range(4, len(data) - 3):
        with pytest.raises(cdr.CdrError):
            cdr.decode(data[:end], fm.Assignment)


def test_a_string_without_its_terminating_nul_is_refused() -> None:
    data = bytearray(cdr.encode(m.String(data="abc")))
    data[4 + 4 + 3] = ord("d")
    with pytest.raises(cdr.CdrError, match="terminating NUL"):
        cdr.decode(bytes(data), m.String)


def test_big_endian_payloads_are_refused() -> None:
    with pytest.raises(cdr.CdrError, match="big-endian"):
        cdr.decode(b"\x00\x00\x00\x00" + b"\x00" * 4, m.UInt32)

"""Share test helpers: waiting without sleeps, collecting callbacks, rosbags conversions."""

from __future__ import annotations

import dataclasses
import functools
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, Generic, TypeVar

import numpy as np
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from cnmpc_fleet.ros import schema

T = TypeVar("T")

MSG_DIR = Path(__file__).resolve().parents[2] / "cnmpc_fleet/ros/interfaces/cnmpc_fleet_msgs/msg"
# Generous: the machine has two cores and may be busy compiling; waits poll and end early.
TIMEOUT_S = 60.0

_NUMPY_DTYPES = {
    "bool": np.bool_,
    "int8": np.int8,
    "uint8": np.uint8,
    "int16": np.int16,
    "uint16": np.uint16,
    "int32": np.int32,
    "uint32": np.uint32,
    "int64": np.int64,
    "uint64": np.uint64,
    "float32": np.float32,
    "float64": np.float64,
}


def wait_until(predicate: Callable[[], bool], timeout: float = TIMEOUT_S, what: str = "") -> None:
    """Poll `predicate` until it holds, failing the test after `timeout` seconds."""
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what or predicate}")
        time.sleep(0.01)


class Inbox(Generic[T]):
    """Collect messages from a callback (any thread) and let the test wait for one."""

    def __init__(self) -> None:
        self.items: list[T] = []
        self.threads: set[str] = set()
        self._cond = threading.Condition()

    def __call__(self, item: T) -> None:
        with self._cond:
            self.items.append(item)
            self.threads.add(threading.current_thread().name)
            self._cond.notify_all()

    def wait_for(
        self, match: Callable[[T], bool] = lambda _: True, timeout: float = TIMEOUT_S
    ) -> T:
        """Return the first collected item that `match`es, waiting up to `timeout` seconds."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                for item in self.items:
                    if match(item):
                        return item
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    raise AssertionError(f"no matching message within {timeout:.0f} s")
                self._cond.wait(remaining)


@functools.cache
def fleet_typestore() -> Typestore:
    """Return a ROS 2 Jazzy type store with our shipped .msg files registered (built once)."""
    store = get_typestore(Stores.ROS2_JAZZY)
    types: dict[str, Any] = {}
    for path in sorted(MSG_DIR.glob("*.msg")):
        types.update(get_types_from_msg(path.read_text(), f"cnmpc_fleet_msgs/msg/{path.stem}"))
    store.register(types)
    return store


def rosbags_to_dict(obj: Any) -> Any:
    """Turn a rosbags message into nested dicts/lists of Python values, like dataclasses.asdict."""
    if hasattr(obj, "__msgtype__"):
        return {
            f.name: rosbags_to_dict(getattr(obj, f.name))
            for f in dataclasses.fields(obj)
            if f.name != "__msgtype__"
        }
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, list):
        return [rosbags_to_dict(v) for v in obj]
    return obj


def to_rosbags(msg: Any, store: Typestore) -> Any:
    """Build the rosbags message equal to message dataclass `msg`."""
    values: dict[str, Any] = {}
    for spec in schema.fields_of(type(msg)):
        value = getattr(msg, spec.name)
        if spec.message is not None:
            values[spec.name] = (
                [to_rosbags(v, store) for v in value] if spec.sequence else to_rosbags(value, store)
            )
        elif (spec.length is not None or spec.sequence) and spec.primitive != "string":
            assert spec.primitive is not None
            values[spec.name] = np.array(value, dtype=_NUMPY_DTYPES[spec.primitive])
        else:
            values[spec.name] = value
    return store.types[schema.ros_type_of(type(msg))](**values)


def _plain(spec: schema.FieldSpec, value: Any) -> Any:
    """Copy one primitive field (scalar, array or sequence) into plain Python values."""
    assert spec.primitive is not None
    kind: Callable[[Any], Any]
    if spec.primitive in ("float32", "float64"):
        kind = float
    elif spec.primitive == "bool":
        kind = bool
    elif spec.primitive == "string":
        kind = str
    else:
        kind = int
    if spec.length is not None or spec.sequence:
        return [kind(v) for v in value]
    return kind(value)


def to_rclpy(msg: Any) -> Any:
    """Build the rclpy message equal to message dataclass `msg`, field by field (a reference)."""
    from cnmpc_fleet.ros.backend_rclpy import ros_class

    out = ros_class(type(msg))()
    for spec in schema.fields_of(type(msg)):
        value = getattr(msg, spec.name)
        if spec.message is not None:
            value = [to_rclpy(v) for v in value] if spec.sequence else to_rclpy(value)
        else:
            value = _plain(spec, value)
        setattr(out, spec.name, value)
    return out


def from_rclpy(ros_msg: Any, cls: type[T]) -> T:
    """Build the message dataclass of type `cls` equal to rclpy message `ros_msg`."""
    values: dict[str, Any] = {}
    for spec in schema.fields_of(cls):
        value = getattr(ros_msg, spec.name)
        if spec.message is not None:
            sub = spec.message
            values[spec.name] = (
                [from_rclpy(v, sub) for v in value] if spec.sequence else from_rclpy(value, sub)
            )
        else:
            values[spec.name] = _plain(spec, value)
    return cls(**values)

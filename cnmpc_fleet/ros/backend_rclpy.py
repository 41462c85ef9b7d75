"""Implement Transport on rclpy, for the deployment container (ROS 2 Jazzy).

Standard messages come from their ROS packages and ours from `cnmpc_fleet_msgs`, which the
container builds from `interfaces/cnmpc_fleet_msgs`. Node logic keeps the plain dataclasses;
this module copies field by field along the layout (`schema.fields_of`) the DDS backend uses,
coercing scalars because rclpy's setters refuse e.g. an `int` for a `float64` field.

Threading: each transport spins a SingleThreadedExecutor on a thread of its own, so callbacks
run there one at a time, as with the DDS backend. A callback that raises is logged and the
message dropped; unhandled, the exception would end the executor's spin and all delivery.
"""

from __future__ import annotations

import contextlib
import importlib
import logging
import threading
from collections.abc import Callable
from typing import Any

import rclpy
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from cnmpc_fleet.ros.naming import resolve_topic
from cnmpc_fleet.ros.schema import FieldSpec, fields_of, per_class, ros_type_of
from cnmpc_fleet.ros.transport import (
    DEFAULT,
    Durability,
    M,
    Publisher,
    Qos,
    Reliability,
    Subscription,
    Transport,
    TransportSettings,
)

log = logging.getLogger(__name__)

_FLOATS = frozenset({"float32", "float64"})


@per_class
def ros_class(cls: type[Any]) -> Any:
    """Import the generated rclpy message class for message dataclass `cls`."""
    package, _, name = ros_type_of(cls).split("/")
    return getattr(importlib.import_module(f"{package}.msg"), name)


def _scalar(value: Any, primitive: str) -> Any:
    """Coerce one primitive value to the Python type rclpy's setters insist on."""
    if primitive in _FLOATS:
        return float(value)
    if primitive == "bool":
        return bool(value)
    if primitive == "string":
        return str(value)
    return int(value)


def _plain(spec: FieldSpec, value: Any) -> Any:
    """Copy one primitive field (scalar, array or sequence) into plain Python values."""
    assert spec.primitive is not None
    if spec.length is not None or spec.sequence:
        return [_scalar(v, spec.primitive) for v in value]
    return _scalar(value, spec.primitive)


def to_ros(msg: object) -> Any:
    """Copy a message dataclass into a new rclpy message."""
    cls = type(msg)
    out = ros_class(cls)()
    for spec in fields_of(cls):
        value = getattr(msg, spec.name)
        if spec.message is not None:
            value = [to_ros(v) for v in value] if spec.sequence else to_ros(value)
        else:
            value = _plain(spec, value)
        setattr(out, spec.name, value)
    return out


def from_ros(ros_msg: Any, cls: type[M]) -> M:
    """Copy an rclpy message into a new message dataclass of type `cls`."""
    values: dict[str, Any] = {}
    for spec in fields_of(cls):
        value = getattr(ros_msg, spec.name)
        if spec.message is not None:
            sub = spec.message
            values[spec.name] = (
                [from_ros(v, sub) for v in value] if spec.sequence else from_ros(value, sub)
            )
        else:
            values[spec.name] = _plain(spec, value)
    return cls(**values)


def ros_qos(qos: Qos) -> Any:
    """Translate a transport Qos into an rclpy QoSProfile."""
    return QoSProfile(  # type: ignore[no-untyped-call]
        history=HistoryPolicy.KEEP_LAST,
        depth=qos.depth,
        reliability=(
            ReliabilityPolicy.RELIABLE
            if qos.reliability is Reliability.RELIABLE
            else ReliabilityPolicy.BEST_EFFORT
        ),
        durability=(
            DurabilityPolicy.TRANSIENT_LOCAL
            if qos.durability is Durability.TRANSIENT_LOCAL
            else DurabilityPolicy.VOLATILE
        ),
    )


class RclpyPublisher(Publisher[M]):
    """Publish message dataclasses through an rclpy publisher."""

    def __init__(self, publisher: Any, topic: str, msg_type: type[M]) -> None:
        self.topic = topic
        self._publisher = publisher
        self._msg_type = msg_type

    def publish(self, msg: M) -> None:
        if type(msg) is not self._msg_type:
            raise TypeError(f"{self.topic} carries {self._msg_type.__name__}, got {type(msg)!r}")
        self._publisher.publish(to_ros(msg))

    def subscription_count(self) -> int:
        return int(self._publisher.get_subscription_count())


class RclpySubscription(Subscription):
    """Deliver rclpy messages as dataclasses until closed."""

    def __init__(
        self,
        node: Any,
        topic: str,
        msg_type: type[M],
        callback: Callable[[M], None],
        qos: Qos,
    ) -> None:
        self.topic = topic
        self._node = node
        self._msg_type: type[Any] = msg_type
        self._callback: Callable[[Any], None] = callback
        # Held while a callback runs so close() returns only once none is running; reentrant
        # so a callback may close its own subscription.
        self._lock = threading.RLock()
        self._closed = False
        self._subscription = node.create_subscription(
            ros_class(msg_type), topic, self._deliver, ros_qos(qos)
        )

    def _deliver(self, ros_msg: Any) -> None:
        with self._lock:
            if self._closed:
                return
            try:
                self._callback(from_ros(ros_msg, self._msg_type))
            except Exception:
                log.exception("callback for %s raised; message dropped", self.topic)

    def close(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._node.destroy_subscription(self._subscription)

    def publisher_count(self) -> int:
        return int(self._node.count_publishers(self.topic))


class RclpyTransport(Transport):
    """Own one rclpy context, node and executor thread."""

    backend = "rclpy"

    def __init__(self, settings: TransportSettings) -> None:
        super().__init__(settings)
        self._context = Context()
        rclpy.init(context=self._context, domain_id=settings.domain_id)
        self._node = rclpy.create_node(settings.node_name, context=self._context)
        self._executor = SingleThreadedExecutor(context=self._context)
        self._executor.add_node(self._node)
        self._subscriptions: list[RclpySubscription] = []
        self._closed = False
        self._thread = threading.Thread(
            target=self._spin, name=f"rclpy-executor-{settings.node_name}", daemon=True
        )
        self._thread.start()

    def _spin(self) -> None:
        with contextlib.suppress(ExternalShutdownException):
            self._executor.spin()

    def publisher(self, topic: str, msg_type: type[M], qos: Qos = DEFAULT) -> Publisher[M]:
        name = resolve_topic(topic)
        publisher = self._node.create_publisher(ros_class(msg_type), name, ros_qos(qos))
        return RclpyPublisher(publisher, name, msg_type)

    def subscribe(
        self, topic: str, msg_type: type[M], callback: Callable[[M], None], qos: Qos = DEFAULT
    ) -> Subscription:
        subscription = RclpySubscription(self._node, resolve_topic(topic), msg_type, callback, qos)
        self._subscriptions.append(subscription)
        return subscription

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if threading.current_thread() is self._thread:
            # From a callback: waiting for the executor's work would wait for ourselves.
            self._executor.shutdown(timeout_sec=0)
        else:
            self._executor.shutdown()
            self._thread.join()
        for subscription in self._subscriptions:
            subscription.close()
        self._node.destroy_node()  # type: ignore[no-untyped-call]
        self._context.try_shutdown()

"""Implement Transport on rclpy (ROS 2 Jazzy, rmw_fastrtps_cpp), the fleet's one ROS stack.

Each Transport is one rclpy node in a context of its own: `rclpy.init` gets the process's
`--ros-args` (remapping, `__ns`, `__node`, `-p name:=value`), so a ROS user steers our nodes the
way they steer any other. Standard messages are their ROS packages' types and ours are
`cnmpc_fleet_msgs`, built into the venv by `python -m cnmpc_fleet.ros.build_msgs`.

Messages cross the rclpy boundary as serialized CDR (`publish(bytes)`, `raw=True` subscriptions)
encoded and decoded by `cdr.py` from the node logic's dataclasses. Measured on the 2-core
machine, building an rclpy `nav_msgs/Odometry` from a dataclass field by field took 380-540 us
(rclpy's setters, numpy covariance arrays) against 18 us for `cdr.encode`; at the proxy's
5000 odometry messages a second that is the difference between two cores and a tenth of one.
The bytes are rmw_fastrtps_cpp's own: `tests/ros/test_ros_wire.py` checks them against rclpy's
`serialize_message`/`deserialize_message`.

Threading: each transport spins a SingleThreadedExecutor on a thread of its own, so callbacks
run there one at a time. A callback that raises is logged and the message dropped; unhandled,
the exception would end the executor's spin and all delivery. Polled subscriptions
(`RclpyPolledSubscription`) are outside the executor: the caller takes their messages on its
own thread.
"""

from __future__ import annotations

import importlib
import logging
import threading
from collections.abc import Callable, Sequence
from typing import Any

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.context import Context
from rclpy.exceptions import (
    InvalidParameterTypeException,
    InvalidParameterValueException,
    ParameterException,
)
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.type_support import check_is_valid_msg_type

from cnmpc_fleet.ros import cdr
from cnmpc_fleet.ros.schema import per_class, ros_type_of
from cnmpc_fleet.ros.transport import (
    DEFAULT,
    Durability,
    M,
    Parameter,
    ParameterValue,
    PolledSubscription,
    Publisher,
    Qos,
    Reliability,
    Subscription,
    Transport,
    TransportSettings,
)

log = logging.getLogger(__name__)


@per_class
def ros_class(cls: type[Any]) -> Any:
    """Import the generated rclpy message class for message dataclass `cls`."""
    package, _, name = ros_type_of(cls).split("/")
    return getattr(importlib.import_module(f"{package}.msg"), name)


def ros_qos(qos: Qos) -> QoSProfile:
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


def descriptor_of(parameter: Parameter) -> ParameterDescriptor:
    """Build the ROS descriptor `ros2 param describe` shows for `parameter`."""
    descriptor = ParameterDescriptor(
        name=parameter.name,
        description=parameter.description,
        additional_constraints=parameter.constraints,
        read_only=parameter.read_only,
    )
    if parameter.minimum is not None and parameter.maximum is not None:
        if isinstance(parameter.default, float):
            descriptor.floating_point_range = [
                FloatingPointRange(
                    from_value=float(parameter.minimum), to_value=float(parameter.maximum), step=0.0
                )
            ]
        elif isinstance(parameter.default, int) and not isinstance(parameter.default, bool):
            descriptor.integer_range = [
                IntegerRange(
                    from_value=int(parameter.minimum), to_value=int(parameter.maximum), step=1
                )
            ]
    return descriptor


class RclpyPublisher(Publisher[M]):
    """Publish message dataclasses through an rclpy publisher, serialized by `cdr`."""

    def __init__(self, owner: RclpyTransport, publisher: Any, topic: str, msg_type: type[M]):
        self.topic = topic
        self._owner = owner
        self._publisher = publisher
        self._msg_type = msg_type

    def publish(self, msg: M) -> None:
        if type(msg) is not self._msg_type:
            raise TypeError(f"{self.topic} carries {self._msg_type.__name__}, got {type(msg)!r}")
        self._owner.check_open()
        self._publisher.publish(cdr.encode(msg))

    def subscription_count(self) -> int:
        return int(self._publisher.get_subscription_count())


class RclpySubscription(Subscription):
    """Deliver serialized messages as dataclasses until closed."""

    def __init__(
        self,
        node: Any,
        topic: str,
        msg_type: type[M],
        callback: Callable[[M], None],
        qos: Qos,
    ) -> None:
        self._node = node
        self._msg_type: type[Any] = msg_type
        self._callback: Callable[[Any], None] = callback
        # Held while a callback runs so close() returns only once none is running; reentrant
        # so a callback may close its own subscription.
        self._lock = threading.RLock()
        self._closed = False
        self._subscription = node.create_subscription(
            ros_class(msg_type), topic, self._deliver, ros_qos(qos), raw=True
        )
        self.topic = str(self._subscription.topic_name)

    def _deliver(self, data: bytes) -> None:
        with self._lock:
            if self._closed:
                return
            try:
                self._callback(cdr.decode(data, self._msg_type))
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


class RclpyPolledSubscription(PolledSubscription[M]):
    """A subscription no executor waits on: `take` reads the DDS reader's history directly.

    It is made with rclpy's own constructor of the C subscription (what
    ``Node.create_subscription`` calls), and is never registered with the node, so the
    executor thread does not wake for its messages; a take is one call into the middleware per
    message (raw CDR) plus `cdr.decode`, on the caller's thread.
    """

    def __init__(self, node: Any, topic: str, msg_type: type[M], qos: Qos) -> None:
        self._node = node
        self._msg_type: type[Any] = msg_type
        self._ros_class = ros_class(msg_type)
        # Imports the type support, as Node.create_subscription does first.
        check_is_valid_msg_type(self._ros_class)  # type: ignore[no-untyped-call]
        self._lock = threading.Lock()
        self._closed = False
        with node.handle:
            self._handle = _rclpy.Subscription(
                node.handle,
                self._ros_class,
                topic,
                ros_qos(qos).get_c_qos_profile(),  # type: ignore[no-untyped-call]
            )
        self.topic = str(self._handle.get_topic_name())

    def take(self) -> list[M]:
        taken: list[M] = []
        with self._lock:
            if self._closed:
                return taken
            while True:
                with self._handle:
                    received = self._handle.take_message(self._ros_class, True)
                if received is None:
                    return taken
                try:
                    taken.append(cdr.decode(received[0], self._msg_type))
                except Exception:
                    log.exception("cannot decode a message on %s; dropped", self.topic)

    def close(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._handle.destroy_when_not_in_use()

    def publisher_count(self) -> int:
        return int(self._node.count_publishers(self.topic))


class RclpyTransport(Transport):
    """Own one rclpy context, node and executor thread."""

    backend = "rclpy"

    def __init__(self, settings: TransportSettings) -> None:
        super().__init__(settings)
        self._context = Context()
        rclpy.init(
            args=["fleet", "--ros-args", *settings.ros_args] if settings.ros_args else None,
            context=self._context,
            domain_id=settings.domain_id,
        )
        self._node = rclpy.create_node(
            settings.node_name, namespace=settings.namespace, context=self._context
        )
        self._executor = SingleThreadedExecutor(context=self._context)
        self._executor.add_node(self._node)
        self._subscriptions: list[RclpySubscription | RclpyPolledSubscription[Any]] = []
        self._topic_types: dict[str, type[Any]] = {}
        self._closed = False
        self._thread = threading.Thread(
            target=self._spin, name=f"rclpy-executor-{settings.node_name}", daemon=True
        )
        self._thread.start()

    @property
    def name(self) -> str:
        return str(self._node.get_fully_qualified_name())

    def _spin(self) -> None:
        try:
            self._executor.spin()
        except ExternalShutdownException:
            pass
        except Exception:
            # close() shuts the context down under the spinning executor; whatever rclpy raises
            # then (an invalid context, a destroyed wait set) is the end of the spin, not a bug.
            if not self._closed:
                raise

    def check_open(self) -> None:
        """Raise RuntimeError once the transport is closed."""
        if self._closed:
            raise RuntimeError(f"transport {self.settings.node_name!r} is closed")

    def _claim(self, topic: str, msg_type: type[Any]) -> None:
        """Refuse a second message type on one topic of this node (DDS would not match it)."""
        known = self._topic_types.setdefault(topic, msg_type)
        if known is not msg_type:
            raise TypeError(f"{topic} already carries {ros_type_of(known)}")

    def publisher(self, topic: str, msg_type: type[M], qos: Qos = DEFAULT) -> Publisher[M]:
        self.check_open()
        self._claim(self._node.resolve_topic_name(topic), msg_type)
        publisher = self._node.create_publisher(ros_class(msg_type), topic, ros_qos(qos))
        return RclpyPublisher(self, publisher, str(publisher.topic_name), msg_type)

    def subscribe(
        self, topic: str, msg_type: type[M], callback: Callable[[M], None], qos: Qos = DEFAULT
    ) -> Subscription:
        self.check_open()
        self._claim(self._node.resolve_topic_name(topic), msg_type)
        subscription = RclpySubscription(self._node, topic, msg_type, callback, qos)
        self._subscriptions.append(subscription)
        return subscription

    def subscribe_polled(
        self, topic: str, msg_type: type[M], qos: Qos = DEFAULT
    ) -> PolledSubscription[M]:
        self.check_open()
        self._claim(self._node.resolve_topic_name(topic), msg_type)
        subscription = RclpyPolledSubscription(self._node, topic, msg_type, qos)
        self._subscriptions.append(subscription)
        return subscription

    def declare_parameters(self, parameters: Sequence[Parameter]) -> dict[str, ParameterValue]:
        self.check_open()
        values: dict[str, ParameterValue] = {}
        for parameter in parameters:
            try:
                declared = self._node.declare_parameter(
                    parameter.name, parameter.default, descriptor_of(parameter)
                )
            except (InvalidParameterValueException, InvalidParameterTypeException) as error:
                raise ValueError(f"ROS parameter {parameter.name}: {error}") from None
            except ParameterException as error:
                raise ValueError(f"ROS parameter {parameter.name}: {error}") from None
            values[parameter.name] = declared.value
        return values

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for subscription in self._subscriptions:
            subscription.close()
        # Shutting the context down wakes the executor's wait and ends its spin; an executor
        # shut down from another thread while it waits was seen to hang now and then.
        self._node.destroy_node()  # type: ignore[no-untyped-call]
        self._context.try_shutdown()
        if threading.current_thread() is not self._thread:
            self._thread.join()
        self._executor.shutdown(timeout_sec=0)

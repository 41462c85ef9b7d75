"""A `Transport` inside one process: publish calls the subscribers' callbacks synchronously.

For measuring the proxy without DDS (``fleet bench proxy --ros loopback``): a message
published on a topic reaches every callback subscribed to it before `publish` returns, on
the publisher's thread, so what is timed is the proxy's own work and nothing of a
middleware's queues, threads or serialisation. Latched topics keep their last message for
late subscribers, as transient-local durability does. Pure: no I/O.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any, ClassVar

from cnmpc_fleet.ros.transport import (
    DEFAULT,
    Durability,
    M,
    Publisher,
    Qos,
    Subscription,
    Transport,
    TransportSettings,
)


def _resolve(topic: str) -> str:
    """Resolve a relative name in the root namespace, as a ROS node without one does."""
    return topic if topic.startswith("/") else f"/{topic}"


class LoopbackTransport(Transport):
    """Topics as lists of callbacks, all in this process."""

    backend: ClassVar[str] = "loopback"

    def __init__(self, node_name: str = "loopback") -> None:
        super().__init__(TransportSettings(node_name, 0))
        self._callbacks: dict[str, list[Callable[[Any], None]]] = {}
        self._latched: dict[str, Any] = {}
        self._publishers: dict[str, int] = {}
        self._lock = threading.Lock()

    def publisher(self, topic: str, msg_type: type[M], qos: Qos = DEFAULT) -> Publisher[M]:
        topic = _resolve(topic)
        with self._lock:
            self._publishers[topic] = self._publishers.get(topic, 0) + 1
        return _LoopbackPublisher(self, topic, qos.durability is Durability.TRANSIENT_LOCAL)

    def subscribe(
        self, topic: str, msg_type: type[M], callback: Callable[[M], None], qos: Qos = DEFAULT
    ) -> Subscription:
        topic = _resolve(topic)
        with self._lock:
            self._callbacks.setdefault(topic, []).append(callback)
            latched = self._latched.get(topic)
        if latched is not None:
            callback(latched)
        return _LoopbackSubscription(self, topic, callback)

    def deliver(self, topic: str, msg: Any, latched: bool) -> None:
        """Call every callback of ``topic`` with ``msg`` (and keep it if latched)."""
        with self._lock:
            if latched:
                self._latched[topic] = msg
            callbacks = list(self._callbacks.get(topic, ()))
        for callback in callbacks:
            callback(msg)

    def remove(self, topic: str, callback: Callable[[Any], None]) -> None:
        """Forget one subscription."""
        with self._lock:
            callbacks = self._callbacks.get(topic, [])
            if callback in callbacks:
                callbacks.remove(callback)

    def count(self, topic: str, subscribers: bool) -> int:
        """Return how many subscribers (or publishers) ``topic`` has."""
        with self._lock:
            if subscribers:
                return len(self._callbacks.get(topic, ()))
            return self._publishers.get(topic, 0)

    def close(self) -> None:
        with self._lock:
            self._callbacks.clear()


class _LoopbackPublisher(Publisher[M]):
    def __init__(self, transport: LoopbackTransport, topic: str, latched: bool) -> None:
        self.topic = topic
        self._transport = transport
        self._latched = latched

    def publish(self, msg: M) -> None:
        self._transport.deliver(self.topic, msg, self._latched)

    def subscription_count(self) -> int:
        return self._transport.count(self.topic, subscribers=True)


class _LoopbackSubscription(Subscription):
    def __init__(
        self, transport: LoopbackTransport, topic: str, callback: Callable[[Any], None]
    ) -> None:
        self.topic = topic
        self._transport = transport
        self._callback = callback

    def close(self) -> None:
        self._transport.remove(self.topic, self._callback)

    def publisher_count(self) -> int:
        return self._transport.count(self.topic, subscribers=False)

"""Implement Transport on the cyclonedds Python binding, speaking ROS 2's wire conventions.

What makes a real ROS 2 node (rmw_cyclonedds_cpp) see our endpoints as its own kind:
- topic `/x/y` is DDS topic `rt/x/y`, type `pkg/msg/T` is `pkg::msg::dds_::T_` (`naming`);
- samples are final structs in XCDR1 (`dds_types`); the DataRepresentation QoS pins XCDR1 on
  every reader and writer, as rmw_cyclonedds_cpp does, so the writer never picks XCDR2 and the
  readers match ROS writers;
- QoS is keep-last `depth` with the reliability and durability of `transport.Qos`.

Serialisation: the binding's own serialiser walks an IDL mirror field by field in Python
(~40 us for a nav_msgs/Odometry each way), which at 100 agents x 50 Hz both ways is most of a
core. Writers and readers therefore hand CDR bytes to the binding's C layer directly
(`ddspy_write`, `ddspy_take`: what `DataWriter.write` and `DataReader.take` call after and
before serialising) and encode with `cdr`, which produces the same bytes about eight times
faster. The mirrors still define the topics' types. `_clayer` is the binding's private layer,
hence the pinned major version in pyproject.toml.

Threading: readers have no listener. Each transport runs one dispatcher thread that waits on a
DDS waitset (one read condition per reader plus a guard condition to wake it), takes samples and
calls the callbacks. Python code thus never runs on Cyclone's receive threads, where a slow
callback or a busy GIL would stall the network stack for every reader in the process.

Unless $CYCLONEDDS_URI names a configuration, the shipped loopback-only one is used, so that
running a node locally never sends DDS traffic off this machine.
"""

from __future__ import annotations

import ctypes as ct
import logging
import os
import threading
from collections.abc import Callable, MutableMapping
from pathlib import Path
from typing import Any, cast

from cyclonedds._clayer import ddspy_take, ddspy_write
from cyclonedds.core import (
    DDSException,
    Entity,
    GuardCondition,
    InstanceState,
    ReadCondition,
    SampleState,
    ViewState,
    WaitSet,
)
from cyclonedds.domain import DomainParticipant
from cyclonedds.pub import DataWriter
from cyclonedds.qos import Policy
from cyclonedds.qos import Qos as DdsQos
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration

from cnmpc_fleet.ros import cdr
from cnmpc_fleet.ros.dds_types import mirror_of
from cnmpc_fleet.ros.naming import dds_topic, resolve_topic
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

LOOPBACK_CONFIG = Path(__file__).resolve().parent / "config" / "cyclonedds-loopback.xml"
CONFIG_ENV = "CYCLONEDDS_URI"
# How long a reliable write may block when the writer's resources are exhausted.
MAX_BLOCKING_TIME_MS = 100
# Upper bound on the dispatcher's sleep; wake-ups normally come from the guard condition.
IDLE_WAIT_S = 1
TAKE_BATCH = 64


def ensure_dds_config(environ: MutableMapping[str, str] = os.environ) -> str:
    """Point Cyclone DDS at the loopback-only configuration unless one was chosen.

    Set in the environment (not passed to one domain) so that every participant of this process,
    and of the processes it starts, is confined the same way.
    """
    if not environ.get(CONFIG_ENV):
        environ[CONFIG_ENV] = LOOPBACK_CONFIG.as_uri()
        log.info("%s unset: using the loopback-only DDS config %s", CONFIG_ENV, LOOPBACK_CONFIG)
    return environ[CONFIG_ENV]


def dds_qos(qos: Qos) -> DdsQos:
    """Translate a transport Qos into the DDS policies rmw_cyclonedds_cpp would set."""
    reliability: Any = (
        Policy.Reliability.Reliable(max_blocking_time=duration(milliseconds=MAX_BLOCKING_TIME_MS))
        if qos.reliability is Reliability.RELIABLE
        else Policy.Reliability.BestEffort
    )
    durability: Any = (
        Policy.Durability.TransientLocal
        if qos.durability is Durability.TRANSIENT_LOCAL
        else Policy.Durability.Volatile
    )
    return DdsQos(
        reliability,
        durability,
        Policy.History.KeepLast(depth=qos.depth),
        Policy.DataRepresentation(use_cdrv0_representation=True),
    )


def _delete(entity: Entity) -> None:
    """Delete a DDS entity (and its children) now instead of at garbage collection.

    cyclonedds-python deletes entities only in `Entity.__del__`, which is idempotent (it
    forgets the handle first), so calling it releases sockets and threads deterministically.
    """
    entity.__del__()


class DdsPublisher(Publisher[M]):
    """Write one message type to one DDS topic."""

    def __init__(
        self,
        writer: DataWriter[Any],
        topic: str,
        msg_type: type[M],
        check_open: Callable[[], None],
    ) -> None:
        self.topic = topic
        self._writer = writer
        self._msg_type = msg_type
        self._check_open = check_open

    def publish(self, msg: M) -> None:
        self._check_open()
        if type(msg) is not self._msg_type:
            raise TypeError(f"{self.topic} carries {self._msg_type.__name__}, got {type(msg)!r}")
        status = ddspy_write(self._writer._ref, cdr.encode(msg))
        if status < 0:
            raise DDSException(status, f"writing a sample to {self.topic}")

    def subscription_count(self) -> int:
        return int(cast(Any, self._writer).get_publication_matched_status().current_count)


class DdsSubscription(Subscription):
    """Take samples from one reader and hand them to a callback, on the dispatcher thread."""

    def __init__(
        self,
        reader: DataReader[Any],
        topic: str,
        msg_type: type[M],
        callback: Callable[[M], None],
        dispatcher: _Dispatcher,
    ) -> None:
        self.topic = topic
        self._reader = reader
        self._msg_type: type[Any] = msg_type
        self._callback: Callable[[Any], None] = callback
        self._dispatcher = dispatcher
        # Held while delivering, so that close() returns only once no callback is running;
        # reentrant so that a callback may close its own subscription.
        self._lock = threading.RLock()
        self._closed = False
        self.token = 0
        self._mask = SampleState.Any | ViewState.Any | InstanceState.Any
        self.condition = ReadCondition(reader, self._mask)

    def deliver(self) -> None:
        """Take every available sample and call the callback on each valid one."""
        with self._lock:
            while not self._closed:
                samples = ddspy_take(self._reader._ref, self._mask, TAKE_BATCH)
                if isinstance(samples, int):
                    raise DDSException(samples, f"taking samples of {self.topic}")
                for data, info in samples:
                    if self._closed:
                        return
                    if info.valid_data:
                        self._handle(data)
                if len(samples) < TAKE_BATCH:
                    return

    def _handle(self, data: bytes) -> None:
        try:
            msg = cdr.decode(data, self._msg_type)
        except cdr.CdrError:
            log.warning("undecodable sample on %s dropped", self.topic, exc_info=True)
            return
        try:
            self._callback(msg)
        except Exception:
            log.exception("callback for %s raised; message dropped", self.topic)

    def close(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._dispatcher.remove(self)
            _delete(self._reader)

    def publisher_count(self) -> int:
        return int(cast(Any, self._reader).get_subscription_matched_status().current_count)


class _Dispatcher:
    """Run subscription callbacks on one thread that waits on a DDS waitset.

    Each condition is attached with a token of our own as its DDS attach value, so a wake-up
    names exactly the readers that have samples: with a hundred per-agent readers and one
    sample per wake-up, taking from every reader each time cost more than the samples did.
    (The binding's `WaitSet.wait` returns only a count, hence its C calls are used directly.)
    """

    _WAKEUP = 1

    def __init__(self, participant: DomainParticipant, name: str) -> None:
        self._waitset = WaitSet(participant)
        self._wakeup = GuardCondition(participant)
        self._attach(self._wakeup, self._WAKEUP)
        self._by_token: dict[int, DdsSubscription] = {}
        self._next_token = self._WAKEUP + 1
        self._triggered = (ct.c_void_p * 1)()
        self._lock = threading.Lock()
        self._stopping = False
        self._thread = threading.Thread(target=self._run, name=f"dds-dispatch-{name}", daemon=True)
        self._thread.start()

    def _attach(self, condition: Entity, token: int) -> None:
        waitset: Any = self._waitset
        status = waitset._waitset_attach(waitset._ref, condition._ref, token)
        if status < 0:
            raise DDSException(status, "attaching a condition to the dispatcher's waitset")

    def add(self, subscription: DdsSubscription) -> None:
        """Start waiting for samples of `subscription` (samples already queued included)."""
        with self._lock:
            token = self._next_token
            self._next_token += 1
            self._attach(subscription.condition, token)
            subscription.token = token
            self._by_token[token] = subscription
        self._wakeup.set(True)

    def remove(self, subscription: DdsSubscription) -> None:
        """Stop waiting for `subscription`; a delivery already started finishes first."""
        with self._lock:
            if self._by_token.pop(subscription.token, None) is not None:
                waitset: Any = self._waitset
                waitset._waitset_detach(waitset._ref, subscription.condition._ref)

    def stop(self) -> None:
        """Stop the thread and wait for it, unless called from a callback on that thread."""
        self._stopping = True
        self._wakeup.set(True)
        if threading.current_thread() is not self._thread:
            self._thread.join()

    def _wait(self) -> list[int]:
        """Block until a condition triggers (or the idle bound); return the triggered tokens."""
        with self._lock:
            capacity = len(self._by_token) + 1
        if len(self._triggered) < capacity:
            self._triggered = (ct.c_void_p * capacity)()
        waitset: Any = self._waitset
        count = waitset._waitset_wait(
            waitset._ref, self._triggered, len(self._triggered), duration(seconds=IDLE_WAIT_S)
        )
        if count < 0:
            raise DDSException(count, "waiting on the dispatcher's waitset")
        return [token for token in self._triggered[: min(count, len(self._triggered))] if token]

    def _run(self) -> None:
        while not self._stopping:
            try:
                tokens = self._wait()
                if self._WAKEUP in tokens:
                    self._wakeup.take()
                with self._lock:
                    ready = [self._by_token.get(token) for token in tokens]
                for subscription in ready:
                    if subscription is not None:
                        subscription.deliver()
            except Exception:
                if self._stopping:
                    return
                log.exception("DDS dispatcher error; continuing")


class DdsTransport(Transport):
    """Own one DDS participant, its topics, writers, readers and dispatcher thread."""

    backend = "cyclonedds"

    def __init__(self, settings: TransportSettings) -> None:
        super().__init__(settings)
        uri = ensure_dds_config()
        try:
            # rmw_cyclonedds_cpp puts the security enclave in the participant's user data.
            self._participant = DomainParticipant(
                settings.domain_id, qos=DdsQos(Policy.Userdata(data=b"enclave=/;"))
            )
        except DDSException as exc:
            raise RuntimeError(
                f"cannot create a DDS participant on domain {settings.domain_id} with "
                f"{CONFIG_ENV}={uri}; Cyclone DDS printed the reason on stderr"
            ) from exc
        self._topics: dict[str, Topic[Any]] = {}
        # The transport owns its endpoints, as an rclpy node does: cyclonedds-python deletes an
        # entity when its Python object is collected, so a publisher the caller dropped would
        # otherwise vanish (and take its latched sample with it).
        self._publishers: list[DdsPublisher[Any]] = []
        self._subscriptions: list[DdsSubscription] = []
        self._lock = threading.Lock()
        self._closed = False
        self._dispatcher = _Dispatcher(self._participant, settings.node_name)

    def _topic(self, topic: str, msg_type: type[Any]) -> Topic[Any]:
        name = dds_topic(topic)
        with self._lock:
            self._check_open()
            if name not in self._topics:
                self._topics[name] = Topic(self._participant, name, mirror_of(msg_type))
            found = self._topics[name]
        if found.data_type is not mirror_of(msg_type):
            raise TypeError(f"{topic} already carries {found.data_type.__idl_typename__}")
        return found

    def publisher(self, topic: str, msg_type: type[M], qos: Qos = DEFAULT) -> Publisher[M]:
        writer = DataWriter(self._participant, self._topic(topic, msg_type), qos=dds_qos(qos))
        publisher = DdsPublisher(writer, resolve_topic(topic), msg_type, self._check_open)
        with self._lock:
            self._check_open()
            self._publishers.append(publisher)
        return publisher

    def subscribe(
        self, topic: str, msg_type: type[M], callback: Callable[[M], None], qos: Qos = DEFAULT
    ) -> Subscription:
        reader = DataReader(self._participant, self._topic(topic, msg_type), qos=dds_qos(qos))
        subscription = DdsSubscription(
            reader, resolve_topic(topic), msg_type, callback, self._dispatcher
        )
        with self._lock:
            self._check_open()
            self._subscriptions.append(subscription)
        self._dispatcher.add(subscription)
        return subscription

    def close(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
        self._dispatcher.stop()
        for subscription in self._subscriptions:
            subscription.close()
        _delete(self._participant)

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError(f"transport of node {self.settings.node_name!r} is closed")

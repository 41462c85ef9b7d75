"""Publish and subscribe to ROS 2 topics through one small interface, on rclpy.

Node logic is written against `Transport` and the plain message dataclasses (pure, testable
without DDS); `backend_rclpy` is the one implementation on real ROS 2 (rclpy, Fast DDS), and
`udp_proxy.loopback_transport` an in-process stand-in for benchmarks of the proxy's own work.

Names follow ROS: a relative topic (`uav7/odometry`) resolves in the node's namespace (set by
`--ros-args -r __ns:=/fleet_a` or `namespace=`), an absolute one (`/uav7/odometry`) does not.

Threading: each Transport delivers its callbacks on one backend thread of its own (rclpy: an
executor thread), never on the thread that subscribed and never two at once for the same
Transport. A callback that blocks delays the other callbacks of its Transport, so callbacks
should hand work to the core or a queue. `publish` may be called from any thread.

A *polled* subscription (`Transport.subscribe_polled`) has no callback: the middleware keeps
the newest ``qos.depth`` messages and the caller takes them when it wants them. For a loop
that reads a 50 Hz stream once per 10 Hz tick this is the cheap way in: on rclpy a callback
costs its executor 320-380 us per message and a take 50 us (measured on the 2-core machine,
5 odometry streams at 50 Hz, `docs/architecture.md`).
"""

from __future__ import annotations

import logging
import os
import threading
from abc import ABC, abstractmethod
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from enum import StrEnum
from types import TracebackType
from typing import ClassVar, Generic, TypeVar

from cnmpc_fleet.ros.dds_env import confine_to_loopback
from cnmpc_fleet.ros.naming import validate_namespace, validate_node_name

log = logging.getLogger(__name__)

M = TypeVar("M")
DOMAIN_ENV = "ROS_DOMAIN_ID"
MAX_DOMAIN_ID = 232
ParameterValue = bool | int | float | str
_process_ros_args: tuple[str, ...] = ()


class Reliability(StrEnum):
    """Choose whether lost samples are repaired (RELIABLE) or skipped (BEST_EFFORT)."""

    RELIABLE = "reliable"
    BEST_EFFORT = "best_effort"


class Durability(StrEnum):
    """Choose whether late subscribers get the last `depth` samples (TRANSIENT_LOCAL)."""

    VOLATILE = "volatile"
    TRANSIENT_LOCAL = "transient_local"


@dataclass(frozen=True)
class Qos:
    """Describe the quality of service of one endpoint; history is always keep-last `depth`."""

    reliability: Reliability = Reliability.RELIABLE
    durability: Durability = Durability.VOLATILE
    depth: int = 10

    def __post_init__(self) -> None:
        if not 1 <= self.depth <= 10_000:
            raise ValueError(f"Qos.depth must be in [1, 10000], got {self.depth}")


DEFAULT = Qos()
LATCHED = Qos(durability=Durability.TRANSIENT_LOCAL, depth=1)
SENSOR_DATA = Qos(reliability=Reliability.BEST_EFFORT, depth=5)


@dataclass(frozen=True)
class Parameter:
    """Declare one ROS parameter of a node: its default, what it means and its bounds.

    Read-only parameters are set at start (`--ros-args -p name:=value`) and shown by
    `ros2 param get/describe`; bounds become the descriptor's range, so ROS refuses a value
    outside them with the parameter's name.
    """

    name: str
    default: ParameterValue
    description: str
    read_only: bool = True
    minimum: float | None = None
    maximum: float | None = None
    constraints: str = ""


class Publisher(ABC, Generic[M]):
    """Write messages of one type to one topic."""

    topic: str

    @abstractmethod
    def publish(self, msg: M) -> None:
        """Send `msg`; never blocks on slow subscribers beyond the backend's short bound."""

    @abstractmethod
    def subscription_count(self) -> int:
        """Return how many subscriptions are matched now (lets startup wait for discovery)."""


class Subscription(ABC):
    """Receive messages of one topic until closed."""

    topic: str

    @abstractmethod
    def close(self) -> None:
        """Stop delivering; the callback is not called once this returns (idempotent)."""

    @abstractmethod
    def publisher_count(self) -> int:
        """Return how many publishers are matched now."""


class PolledSubscription(ABC, Generic[M]):
    """Keep the newest messages of one topic until they are taken; no callback, no thread."""

    topic: str

    @abstractmethod
    def take(self) -> list[M]:
        """Return the messages received since the last take, oldest first: at most the
        subscription's ``qos.depth`` newest (keep-last). Empty once closed."""

    @abstractmethod
    def close(self) -> None:
        """Stop receiving (idempotent)."""

    @abstractmethod
    def publisher_count(self) -> int:
        """Return how many publishers are matched now."""


class _QueuedSubscription(PolledSubscription[M]):
    """A polled subscription over a callback one: the generic form of any Transport."""

    def __init__(self, transport: Transport, topic: str, msg_type: type[M], qos: Qos) -> None:
        self._lock = threading.Lock()
        self._queue: deque[M] = deque(maxlen=qos.depth)
        self._subscription = transport.subscribe(topic, msg_type, self._keep, qos)
        self.topic = self._subscription.topic

    def _keep(self, msg: M) -> None:
        with self._lock:
            self._queue.append(msg)

    def take(self) -> list[M]:
        with self._lock:
            taken = list(self._queue)
            self._queue.clear()
        return taken

    def close(self) -> None:
        self._subscription.close()
        with self._lock:
            self._queue.clear()

    def publisher_count(self) -> int:
        return self._subscription.publisher_count()


class Transport(ABC):
    """Own one ROS node (one DDS participant) and its publishers and subscriptions."""

    backend: ClassVar[str]

    def __init__(self, settings: TransportSettings) -> None:
        self.settings = settings

    @abstractmethod
    def publisher(self, topic: str, msg_type: type[M], qos: Qos = DEFAULT) -> Publisher[M]:
        """Create a publisher of `msg_type` on `topic` (absolute, or relative to `/`)."""

    @abstractmethod
    def subscribe(
        self, topic: str, msg_type: type[M], callback: Callable[[M], None], qos: Qos = DEFAULT
    ) -> Subscription:
        """Call `callback(msg)` on the backend thread for every message received on `topic`."""

    def subscribe_polled(
        self, topic: str, msg_type: type[M], qos: Qos = DEFAULT
    ) -> PolledSubscription[M]:
        """Subscribe to `topic` without a callback: `PolledSubscription.take` hands over what
        arrived (the newest ``qos.depth``). Backends override it where a take is cheaper than a
        callback (rclpy); this generic form queues from an ordinary subscription."""
        return _QueuedSubscription(self, topic, msg_type, qos)

    @property
    def name(self) -> str:
        """Return the node's fully qualified name (`/fleet_a/cnmpc_1`)."""
        namespace = self.settings.namespace.rstrip("/")
        return f"{namespace}/{self.settings.node_name}"

    def declare_parameters(self, parameters: Sequence[Parameter]) -> dict[str, ParameterValue]:
        """Declare `parameters` on the node and return their values (overrides applied).

        Raises ValueError naming the parameter when an override is out of range or of the wrong
        type. Transports without ROS parameters return the defaults.
        """
        return {parameter.name: parameter.default for parameter in parameters}

    @abstractmethod
    def close(self) -> None:
        """Release the node, its endpoints and its thread (idempotent)."""

    def __enter__(self) -> Transport:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


@dataclass(frozen=True)
class TransportSettings:
    """Hold what a Transport needs, read from arguments and environment in one place."""

    node_name: str
    domain_id: int
    namespace: str = ""
    ros_args: tuple[str, ...] = ()

    @classmethod
    def resolve(
        cls,
        node_name: str,
        namespace: str = "",
        ros_args: Sequence[str] | None = None,
        environ: Mapping[str, str] | None = None,
    ) -> TransportSettings:
        """Validate the names; take the domain from $ROS_DOMAIN_ID and the process's ROS args."""
        env = os.environ if environ is None else environ
        args = _process_ros_args if ros_args is None else tuple(ros_args)
        return cls(
            validate_node_name(node_name), domain_id_from(env), validate_namespace(namespace), args
        )


def use_ros_args(ros_args: Sequence[str]) -> None:
    """Give every Transport this process opens from now on these ROS arguments.

    `ros_args` are the tokens after `--ros-args` (as `split_ros_args` returns them), applied to
    each node's context as ROS applies them: remapping (`-r from:=to`, `-r __ns:=/fleet_a`,
    `-r __node:=name`), parameters (`-p name:=value`, `--params-file FILE`), logging options.
    """
    global _process_ros_args
    _process_ros_args = tuple(ros_args)


def split_ros_args(argv: Sequence[str]) -> tuple[list[str], list[str]]:
    """Split a command line into its own arguments and the ROS arguments, as rclpy does.

    ROS arguments run from each `--ros-args` to the next `--` or the end; both markers are
    dropped. Returns (own arguments, ROS arguments).
    """
    own: list[str] = []
    ros: list[str] = []
    in_ros = False
    for token in argv:
        if token == "--ros-args":
            in_ros = True
        elif in_ros and token == "--":
            in_ros = False
        elif in_ros:
            ros.append(token)
        else:
            own.append(token)
    return own, ros


def domain_id_from(environ: Mapping[str, str]) -> int:
    """Read $ROS_DOMAIN_ID as ROS does: unset or empty means 0."""
    raw = environ.get(DOMAIN_ENV, "").strip()
    if not raw:
        return 0
    if not raw.isdigit() or int(raw) > MAX_DOMAIN_ID:
        raise ValueError(f"{DOMAIN_ENV} must be an integer in [0, {MAX_DOMAIN_ID}]; got {raw!r}")
    return int(raw)


def open_transport(
    node_name: str, namespace: str = "", ros_args: Sequence[str] | None = None
) -> Transport:
    """Open an rclpy node `node_name` (in `namespace`; default: the process's ROS arguments).

    Confines DDS to loopback first when the user chose no discovery (`dds_env`).
    """
    settings = TransportSettings.resolve(node_name, namespace, ros_args)
    confined = confine_to_loopback()
    if confined:
        log.info("DDS confined to loopback: %s", confined)
    from cnmpc_fleet.ros.backend_rclpy import RclpyTransport

    transport = RclpyTransport(settings)
    log.info("ROS node %s in domain %d", transport.name, settings.domain_id)
    return transport

"""Publish and subscribe to ROS 2 topics through one small interface with two backends.

Node logic is written against `Transport` and the plain message dataclasses, so the same node
runs on rclpy in the deployment container and on the pure cyclonedds backend here (where rclpy
cannot be installed); both speak the ROS 2 wire protocol, so either meets real ROS nodes.

Threading: each Transport delivers its callbacks on one backend thread of its own (rclpy: an
executor thread; cyclonedds: a dispatcher thread waiting on a DDS waitset), never on the thread
that subscribed and never two at once for the same Transport. A callback that blocks delays the
other callbacks of its Transport, so callbacks should hand work to the core or a queue.
`publish` may be called from any thread, callbacks included.
"""

from __future__ import annotations

import importlib.util
import logging
import os
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from enum import StrEnum
from types import TracebackType
from typing import ClassVar, Generic, TypeVar

from cnmpc_fleet.ros.dds_env import confine_to_loopback
from cnmpc_fleet.ros.naming import validate_node_name

log = logging.getLogger(__name__)

M = TypeVar("M")
BACKENDS = ("rclpy", "cyclonedds")
BACKEND_ENV = "FLEET_ROS_BACKEND"
DOMAIN_ENV = "ROS_DOMAIN_ID"
MAX_DOMAIN_ID = 232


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
    backend: str
    domain_id: int

    @classmethod
    def resolve(
        cls,
        node_name: str,
        backend: str | None = None,
        environ: Mapping[str, str] | None = None,
        rclpy_available: bool | None = None,
    ) -> TransportSettings:
        """Pick the backend (argument, then $FLEET_ROS_BACKEND, then rclpy if importable)."""
        env = os.environ if environ is None else environ
        if rclpy_available is None:
            rclpy_available = importlib.util.find_spec("rclpy") is not None
        chosen = backend or env.get(BACKEND_ENV) or ("rclpy" if rclpy_available else "cyclonedds")
        if chosen not in BACKENDS:
            source = "backend argument" if backend else BACKEND_ENV
            raise ValueError(f"{source} must be one of {', '.join(BACKENDS)}; got {chosen!r}")
        return cls(validate_node_name(node_name), chosen, domain_id_from(env))


def domain_id_from(environ: Mapping[str, str]) -> int:
    """Read $ROS_DOMAIN_ID as ROS does: unset or empty means 0."""
    raw = environ.get(DOMAIN_ENV, "").strip()
    if not raw:
        return 0
    if not raw.isdigit() or int(raw) > MAX_DOMAIN_ID:
        raise ValueError(f"{DOMAIN_ENV} must be an integer in [0, {MAX_DOMAIN_ID}]; got {raw!r}")
    return int(raw)


def open_transport(node_name: str, backend: str | None = None) -> Transport:
    """Open a Transport for node `node_name` on the chosen backend (see TransportSettings)."""
    settings = TransportSettings.resolve(node_name, backend)
    confined = confine_to_loopback()
    if confined:
        log.info("DDS confined to loopback: %s", confined)
    log.info(
        "ROS transport: node=%s backend=%s domain=%d",
        settings.node_name,
        settings.backend,
        settings.domain_id,
    )
    if settings.backend == "rclpy":
        from cnmpc_fleet.ros.backend_rclpy import RclpyTransport

        return RclpyTransport(settings)
    from cnmpc_fleet.ros.backend_dds import DdsTransport

    return DdsTransport(settings)

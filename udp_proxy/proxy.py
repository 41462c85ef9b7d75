"""The proxy process: one UDP endpoint for every agent, ROS 2 topics on the cluster side.

The shell around `ProxyCore`: it owns the socket, the ROS endpoints, the clock, the state file
and its threads, and does nothing the core could decide.

* receive thread: datagram -> core -> publish ``/uav<i>/odometry``; the first authenticated
  frame of an agent creates its publishers and its ``/uav<i>/command`` subscription.
  each authenticated agent address gets a connected socket of its own, read before the main
  socket, which is read within a budget (`intake`: a storm neither queues ahead of the
  agents nor, beyond that budget, costs the proxy CPU);
* the transport's callback thread: ``/uav<i>/command`` -> core -> ``sendto`` the agent's
  learned address; ``/fleet/assignment`` (latched) -> core;
* link thread: every agent's ``/uav<i>/link`` at ``link_rate``, staggered;
* state thread (with ``--state FILE``): the routing state and replay floors
  (`persisted`) written every ``state_interval`` and on close, read back on start.

Every agent the proxy knows of before hearing it (the assignment's, the state file's) gets
its ROS endpoints at once, so the controllers discover them while the proxy is still
starting, not after the agent's first frame (a restart's gap was mostly that discovery).

Standby (``--standby``): while another proxy holds the UDP port, this one runs warm (ROS
endpoints open and discovered, the assignment taken, nothing published or sent) and tries
to bind the port every ``TAKEOVER_POLL_S``. The kernel frees the port the moment the active
process dies, even by SIGKILL; the standby then re-reads the shared state file (replay
floors, active pairs), starts its threads and hears every agent with its next odometry
(20 ms), answering with the commands the controllers already send to its subscriptions.

The core is not thread-safe; one lock serialises it, held only for the core's own work
(microseconds), never while publishing or sending. Nothing a peer sends can raise out of
the receive loop: the codec never raises, and an error publishing is counted and logged.
"""

from __future__ import annotations

import logging
import os
import socket
import threading
import time
from collections import Counter
from pathlib import Path

from cnmpc_fleet.contracts import ASSIGNMENT_TOPIC, agent_topic
from cnmpc_fleet.http.probes import ProbeServer
from cnmpc_fleet.ros import topics
from cnmpc_fleet.ros.fleet_msgs import Assignment, AttitudeThrustCommand, LinkState
from cnmpc_fleet.ros.msgs import Odometry
from cnmpc_fleet.ros.transport import LATCHED, Publisher, Subscription, Transport
from udp_proxy.core import Outgoing, ProxyCore, Snapshot
from udp_proxy.intake import Intake
from udp_proxy.link_state import Address
from udp_proxy.metrics import ShellCounters, render
from udp_proxy.persisted import StateError, capture, from_json, restore, to_json
from udp_proxy.settings import ProxySettings, SettingsError, format_address

LOG = logging.getLogger(__name__)
POLL_S = 0.2
"""How often the receive loop wakes without traffic, to notice a stop and prove it lives."""
FAILOVER_POLL_S = 0.01
"""How often the proxy checks for a silent controller instance (hot standby)."""
TAKEOVER_POLL_S = 0.01
"""How often a standby tries to bind the port the active proxy holds."""
STALL_S = 5.0
"""/healthz fails once the receive loop has not come round for this long."""


class _Endpoints:
    """The ROS endpoints of one agent."""

    def __init__(self, odometry: Publisher[Odometry], link: Publisher[LinkState]) -> None:
        self.odometry = odometry
        self.link = link
        self.command: Subscription | None = None


class Proxy:
    """One running proxy; `start` it, `close` it (the transport stays the caller's)."""

    def __init__(
        self,
        settings: ProxySettings,
        key: bytes,
        transport: Transport,
        sock: socket.socket | None = None,
    ) -> None:
        """``sock``: an already bound UDP socket to serve (a worker's, `shards`); else bind."""
        self.settings = settings
        self.core = ProxyCore(key, settings.core())
        self._transport = transport
        self._lock = threading.Lock()
        self._counter_lock = threading.Lock()
        self._endpoints_lock = threading.Lock()
        self._endpoints: dict[int, _Endpoints] = {}
        self._last_assignment: Assignment | None = None
        self._counters = {
            "sent": 0,
            "send_errors": 0,
            "publish_errors": 0,
            "receive_errors": 0,
            "state_errors": 0,
        }
        self._address_of: dict[int, Address] = {}
        self._agents_at: Counter[Address] = Counter()
        if settings.state_file is not None:
            self._load_state(settings.state_file)
        self._stop = threading.Event()
        self._heartbeat = time.monotonic()
        self._started = time.monotonic()
        self.took_over_at: float | None = None
        """monotonic time a standby took the port over (None: it never was one, or waits)"""
        own_socket = sock is None
        if sock is None and not settings.standby:
            sock = _bind(settings.listen, settings.receive_buffer)
        elif sock is None:
            sock = _try_bind(settings.listen, settings.receive_buffer)
        self._socket: socket.socket | None = sock
        self._isolate = own_socket
        """agents get connected sockets of their own (`intake`); not for a worker's socket"""
        self._intake: Intake | None = None
        self._http: ProbeServer | None = None
        if settings.metrics is not None:
            try:
                host, port = settings.metrics
                self._http = ProbeServer(
                    host, port, healthy=self.healthy, ready=self.healthy, metrics=self.metrics_text
                )
            except OSError as error:
                if self._socket is not None:
                    self._socket.close()
                raise SettingsError(
                    f"--metrics: cannot serve on {format_address(settings.metrics)}: "
                    f"{error.strerror}"
                ) from error
        self._threads = [
            threading.Thread(target=self._receive_loop, name="proxy-receive", daemon=True),
            threading.Thread(target=self._link_loop, name="proxy-link", daemon=True),
            threading.Thread(target=self._failover_loop, name="proxy-failover", daemon=True),
        ]
        if settings.state_file is not None:
            self._threads.append(
                threading.Thread(target=self._state_loop, name="proxy-state", daemon=True)
            )
        self._standby_thread = threading.Thread(
            target=self._standby_loop, name="proxy-standby", daemon=True
        )
        self._assignments: Subscription | None = None

    @property
    def address(self) -> Address:
        """Return the UDP endpoint agents send to (a waiting standby's: the one it waits for)."""
        if self._socket is None:
            return self.settings.listen
        host, port = self._socket.getsockname()[:2]
        return str(host), int(port)

    @property
    def serving(self) -> bool:
        """Whether this proxy holds the UDP port (False: a standby still waiting)."""
        return self._socket is not None

    @property
    def metrics_address(self) -> Address | None:
        """Return the HTTP endpoint of /metrics and /healthz, if served."""
        return None if self._http is None else self._http.address

    def start(self) -> Proxy:
        """Subscribe to the assignment, open the known agents' endpoints, start the threads
        (a standby: its takeover loop) and the HTTP server."""
        self._assignments = self._transport.subscribe(
            ASSIGNMENT_TOPIC, Assignment, self._on_assignment, LATCHED
        )
        with self._lock:
            known = known_agents(self.core)
        for agent_id in known:
            self._endpoints_of(agent_id)
        if self._socket is None:
            self._standby_thread.start()
        else:
            self._start_serving()
        if self._http is not None:
            self._http.start()
        LOG.info(
            "proxy %s udp://%s, metrics %s",
            "on" if self._socket is not None else "standing by for",
            format_address(self.address),
            "off" if self._http is None else f"http://{format_address(self._http.address)}",
        )
        return self

    def _start_serving(self) -> None:
        assert self._socket is not None
        self._intake = Intake(self._socket, self._isolate)
        self._heartbeat = time.monotonic()
        for thread in self._threads:
            thread.start()

    def _standby_loop(self) -> None:
        """Try to bind the port until the active proxy frees it, then take over."""
        while not self._stop.wait(TAKEOVER_POLL_S):
            self._heartbeat = time.monotonic()
            sock = _try_bind(self.settings.listen, self.settings.receive_buffer)
            if sock is not None:
                self._take_over(sock)
                return

    def _take_over(self, sock: socket.socket) -> None:
        """Serve on ``sock`` from the state the active proxy left in the state file."""
        if self.settings.state_file is not None:
            self._load_state(self.settings.state_file)
        with self._lock:
            if self._last_assignment is not None:
                self.core.on_assignment(self._last_assignment)
            known = known_agents(self.core)
        for agent_id in known:
            self._endpoints_of(agent_id)
        self._socket = sock
        self.took_over_at = time.monotonic()
        self._start_serving()
        LOG.info("standby took over udp://%s", format_address(self.address))

    def close(self) -> None:
        """Stop the threads, unsubscribe, close the socket and the HTTP server."""
        self._stop.set()
        for thread in self._threads:
            if thread.is_alive():
                thread.join(timeout=5.0)
        if self._standby_thread.is_alive():
            self._standby_thread.join(timeout=5.0)
        with self._endpoints_lock:
            subscriptions = [e.command for e in self._endpoints.values()] + [self._assignments]
        for subscription in subscriptions:
            if subscription is not None:
                subscription.close()
        if self.settings.state_file is not None and self._socket is not None:
            self.save_state()
        if self._http is not None:
            self._http.close()
        if self._intake is not None:
            self._intake.close()
        if self._socket is not None:
            self._socket.close()

    def __enter__(self) -> Proxy:
        return self.start()

    def __exit__(self, *_exc: object) -> None:
        self.close()

    def snapshot(self) -> Snapshot:
        """Return a consistent copy of the core's counters and estimates."""
        with self._lock:
            return self.core.snapshot()

    def shell_counters(self) -> ShellCounters:
        """Return what the shell counted (socket and ROS errors)."""
        with self._counter_lock:
            counts = dict(self._counters)
        return ShellCounters(
            datagrams_sent=counts["sent"],
            send_errors=counts["send_errors"],
            publish_errors=counts["publish_errors"],
            receive_errors=counts["receive_errors"],
            state_errors=counts["state_errors"],
            unknown_budget_exhausted=0 if self._intake is None else self._intake.unknown_unread,
            uptime_s=time.monotonic() - self._started,
        )

    def metrics_text(self) -> str:
        """Return the Prometheus text of /metrics."""
        return render(self.snapshot(), self.shell_counters(), time.time_ns())

    def healthy(self) -> bool:
        """Return whether the receive loop (a waiting standby: its takeover loop) is
        running and came round recently."""
        loop = self._threads[0] if self._socket is not None else self._standby_thread
        alive = loop.is_alive() and not self._stop.is_set()
        return alive and time.monotonic() - self._heartbeat < STALL_S

    def _receive_loop(self) -> None:
        intake = self._intake
        assert intake is not None
        while not self._stop.is_set():
            self._heartbeat = time.monotonic()
            try:
                batch = intake.read(POLL_S)
            except OSError as error:
                if self._stop.is_set():
                    return
                self._count("receive_errors", "receive failed: %s", error)
                continue
            for data, sender, received_ns in batch:
                self._handle(data, sender, received_ns)

    def _handle(self, data: bytes, sender: Address, received_ns: int) -> None:
        try:
            self._on_datagram(data, sender, received_ns)
        except Exception:
            self._count("publish_errors", "handling a datagram failed", exc_info=True)

    def _on_datagram(self, data: bytes, sender: Address, received_ns: int) -> None:
        with self._lock:
            heard = self.core.on_datagram(data, sender, received_ns)
        if heard is None:
            return
        self._learn(heard.agent_id, sender)
        endpoints = self._endpoints_of(heard.agent_id)
        if heard.odometry is not None:
            endpoints.odometry.publish(heard.odometry)
        if heard.reply is not None:
            self._send_datagram(heard.agent_id, *heard.reply)

    def _learn(self, agent_id: int, sender: Address) -> None:
        """Remember the address an agent authenticated from (one per agent: bounded)."""
        previous = self._address_of.get(agent_id)
        if previous == sender:
            return
        if previous is not None:
            self._agents_at[previous] -= 1
            if self._agents_at[previous] <= 0:
                del self._agents_at[previous]
                if self._intake is not None:
                    self._intake.forget(previous)
        self._address_of[agent_id] = sender
        self._agents_at[sender] += 1
        if self._intake is not None:
            self._intake.learn(sender)

    def _endpoints_of(self, agent_id: int) -> _Endpoints:
        """Return an agent's ROS endpoints, created on first need (heard, or known from the
        assignment or the state file)."""
        endpoints = self._endpoints.get(agent_id)
        if endpoints is not None:
            return endpoints
        with self._endpoints_lock:
            endpoints = self._endpoints.get(agent_id)
            if endpoints is None:
                endpoints = self._open_agent(agent_id)
        return endpoints

    def _open_agent(self, agent_id: int) -> _Endpoints:
        """Create the ROS endpoints of an agent (call under the endpoints lock)."""
        endpoints = _Endpoints(
            self._transport.publisher(
                agent_topic(agent_id, "odometry"), Odometry, topics.STREAM_PUBLISHER
            ),
            self._transport.publisher(
                agent_topic(agent_id, "link"), LinkState, topics.STREAM_PUBLISHER
            ),
        )
        self._endpoints[agent_id] = endpoints
        endpoints.command = self._transport.subscribe(
            agent_topic(agent_id, "command"),
            AttitudeThrustCommand,
            lambda msg: self._on_command(agent_id, msg),
            topics.STREAM_SUBSCRIBER,
        )
        LOG.info("agent %d: uav%d/* open", agent_id, agent_id)
        return endpoints

    def _on_command(self, agent_id: int, msg: AttitudeThrustCommand) -> None:
        if self._socket is None:
            return  # a waiting standby sends nothing
        now = time.time_ns()
        with self._lock:
            outgoing = self.core.on_command(agent_id, msg, now)
        if isinstance(outgoing, Outgoing):
            self._send(outgoing)

    def _send(self, outgoing: Outgoing) -> None:
        self._send_datagram(outgoing.agent_id, outgoing.address, outgoing.datagram)

    def _send_datagram(self, agent_id: int, address: Address, datagram: bytes) -> None:
        assert self._socket is not None
        try:
            self._socket.sendto(datagram, address)  # blocking or not: UDP never waits long
        except OSError as error:
            self._count("send_errors", "agent %d: send failed: %s", agent_id, error)
            return
        with self._counter_lock:
            self._counters["sent"] += 1

    def _on_assignment(self, msg: Assignment) -> None:
        with self._lock:
            taken = self.core.on_assignment(msg)
            if taken:
                self._last_assignment = msg
                known = known_agents(self.core)
        if taken:
            for agent_id in known:
                self._endpoints_of(agent_id)
        LOG.info(
            "assignment generation %d of fleet %r: %s",
            msg.generation,
            msg.fleet,
            "taken" if taken else "ignored",
        )

    def _failover_loop(self) -> None:
        """Hand an agent to a standby controller instance once its driver falls silent."""
        while not self._stop.wait(FAILOVER_POLL_S):
            with self._lock:
                outgoing = self.core.fail_over(time.time_ns())
            for command in outgoing:
                LOG.info(
                    "agent %d: controller %s failed over to another instance",
                    command.agent_id,
                    command.pair.controller,
                )
                self._send(command)

    def _link_loop(self) -> None:
        """Publish each agent's LinkState once a period, staggered over the period.

        One agent at a time, each under the lock only for its own estimate, and waiting
        between agents: a burst for the whole fleet would hold the lock and the interpreter
        for milliseconds, and every frame arriving meanwhile would wait.
        """
        period = 1.0 / self.settings.link_rate
        while not self._stop.is_set():
            with self._lock:
                agents = self.core.agent_ids()
            slot = period / max(1, len(agents))
            for agent_id in agents or [0]:
                if self._stop.wait(slot):
                    return
                if agent_id:
                    self._publish_link(agent_id)

    def _publish_link(self, agent_id: int) -> None:
        with self._lock:
            state = self.core.link_state(agent_id, time.time_ns())
        endpoints = self._endpoints.get(agent_id)
        if state is None or endpoints is None:
            return
        try:
            endpoints.link.publish(state)
        except Exception:
            self._count("publish_errors", "publishing link state failed", exc_info=True)

    def save_state(self) -> None:
        """Write the state file atomically (a crash mid-write leaves the previous one)."""
        path = self.settings.state_file
        assert path is not None
        with self._lock:
            state = capture(self.core, time.time_ns())  # copies: render outside the lock
        text = to_json(state)
        partial = path.with_name(f".{path.name}.partial")
        try:
            partial.write_text(text, encoding="utf-8")
            os.replace(partial, path)
        except OSError as error:
            self._count("state_errors", "cannot write the state file %s: %s", path, error)

    def _load_state(self, path: Path) -> None:
        """Restore the core from the state file; a bad file is set aside, never fatal."""
        try:
            text = path.read_text(encoding="utf-8")
        except FileNotFoundError:
            LOG.info("no state file at %s: starting fresh", path)
            return
        except OSError as error:
            self._count("state_errors", "cannot read the state file %s: %s", path, error)
            return
        try:
            state = from_json(text)
            restore(self.core, state)
        except StateError as error:
            aside = path.with_name(f"{path.name}.bad")
            self._count("state_errors", "state file %s set aside as %s: %s", path, aside, error)
            os.replace(path, aside)
            return
        LOG.info(
            "restored from %s (saved %.1f s ago): assignment generation %s, %d active agents",
            path,
            (time.time_ns() - state.saved_ns) / 1e9,
            state.generation,
            len(state.active),
        )

    def _state_loop(self) -> None:
        while not self._stop.wait(self.settings.state_interval):
            self.save_state()

    def _count(self, counter: str, message: str, *args: object, exc_info: bool = False) -> None:
        """Count an error; log the first and then every thousandth, so a flood stays cheap."""
        with self._counter_lock:
            self._counters[counter] += 1
            count = self._counters[counter]
        if count % 1000 == 1:
            LOG.warning(message + " (%d so far)", *args, count, exc_info=exc_info)


def known_agents(core: ProxyCore) -> list[int]:
    """Return the agents a proxy should have endpoints for before hearing them: owned in the
    assignment, active in a migration, or heard before a restart (replay floors)."""
    router = core.router
    floors = core.receiver.window.highest()
    limit = core.config.max_agent_id
    agents = set(router.owners) | set(router.active) | {agent for agent, _kind in floors}
    return sorted(agent for agent in agents if 1 <= agent <= limit)


def _try_bind(address: Address, receive_buffer: int) -> socket.socket | None:
    """Bind like `_bind`, or return None while another socket holds the port."""
    try:
        return _bind(address, receive_buffer)
    except SettingsError:
        return None


def _bind(address: Address, receive_buffer: int) -> socket.socket:
    """Open the one UDP socket every agent sends to and every command leaves from."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, receive_buffer)
        sock.bind(address)
    except OSError as error:
        sock.close()
        raise SettingsError(
            f"--listen: cannot bind {format_address(address)}: {error.strerror or error}"
        ) from error
    sock.settimeout(POLL_S)
    return sock

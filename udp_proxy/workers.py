"""`fleet proxy --workers N`: N proxy processes on one port, supervised by this one.

The parent binds the steered socket group (`shards`) and starts one worker per socket, spawned
(a fresh interpreter that receives its socket; a fork would copy the parent's threads' locks).
Each worker is a whole proxy (`Proxy` on its socket, its own ROS node ``fleet_proxy_<k>``,
metrics endpoint and state file) for the agents the kernel steers to it. The parent restarts
a worker that exits on the same socket, and on SIGTERM stops them all.

The configured metrics address is the parent's: ``/healthz`` and ``/readyz`` answer 200 while
every worker process is alive (what a Deployment's probes should see), ``/metrics`` has the
workers' liveness and restarts. Worker ``k`` serves its own ``/metrics`` (the agents' figures)
on that port + 1 + k (port 0: any free port, logged), and keeps its state in ``FILE.<k>``
(agents never change workers, so each file holds its agents only).
"""

from __future__ import annotations

import dataclasses
import logging
import multiprocessing
import os
import signal
import socket
import threading
from collections.abc import Callable
from multiprocessing.process import BaseProcess

from cnmpc_fleet.http.probes import ProbeServer
from cnmpc_fleet.ros.transport import open_transport
from udp_proxy.link_state import Address
from udp_proxy.proxy import Proxy
from udp_proxy.settings import ProxySettings
from udp_proxy.shards import bind_shards

LOG = logging.getLogger("fleet.proxy")
RESTART_DELAY_S = 1.0
"""Wait before restarting a worker that exited, so a worker that cannot start cannot spin."""


def worker_settings(settings: ProxySettings, index: int) -> ProxySettings:
    """Return worker ``index``'s settings: its metrics port and state file."""
    metrics = settings.metrics
    if metrics is not None and metrics[1] != 0:
        metrics = (metrics[0], metrics[1] + 1 + index)
    state = settings.state_file
    if state is not None:
        state = state.with_name(f"{state.name}.{index}")
    return dataclasses.replace(settings, metrics=metrics, state_file=state)


def run_workers(
    settings: ProxySettings,
    key: bytes,
    stop: threading.Event,
    on_start: Callable[[int, int], None] = lambda _index, _pid: None,
    on_bound: Callable[[Address], None] = lambda _address: None,
) -> int:
    """Serve ``settings.listen`` with ``settings.workers`` processes until ``stop``; return 0.

    ``on_bound`` gets the address once the sockets are bound, ``on_start`` the index and pid
    of every worker (re)started.
    """
    workers = settings.workers
    sockets = bind_shards(settings.listen, workers, settings.receive_buffer)
    address = (settings.listen[0], int(sockets[0].getsockname()[1]))
    LOG.info("udp://%s:%d served by %d workers", *address, workers)
    on_bound(address)
    context = multiprocessing.get_context("spawn")
    processes: dict[int, BaseProcess] = {}
    restarts = 0
    probes = _probes(settings, processes, lambda: restarts)

    def start(index: int) -> None:
        process = context.Process(
            target=_worker,
            args=(index, worker_settings(settings, index), key, sockets[index]),
            name=f"proxy-worker-{index}",
            daemon=True,
        )
        process.start()
        processes[index] = process
        assert process.pid is not None
        LOG.info("worker %d: pid %d", index, process.pid)
        on_start(index, process.pid)

    try:
        for index in range(workers):
            start(index)
        while not stop.wait(0.2):
            for index, process in list(processes.items()):
                if not process.is_alive():
                    restarts += 1
                    LOG.warning(
                        "worker %d exited with code %s; restarting it (%d restarts)",
                        index,
                        process.exitcode,
                        restarts,
                    )
                    if stop.wait(RESTART_DELAY_S):
                        break
                    start(index)
    finally:
        if probes is not None:
            probes.close()
        for process in processes.values():
            if process.is_alive() and process.pid is not None:
                os.kill(process.pid, signal.SIGTERM)
        for process in processes.values():
            process.join(timeout=15)
            if process.is_alive():
                process.kill()
        for sock in sockets:
            sock.close()
    return 0


def _probes(
    settings: ProxySettings, processes: dict[int, BaseProcess], restarts: Callable[[], int]
) -> ProbeServer | None:
    """Serve the group's health on the configured metrics address (None: not configured)."""
    if settings.metrics is None:
        return None

    def alive() -> bool:
        return len(processes) == settings.workers and all(p.is_alive() for p in processes.values())

    def metrics() -> str:
        lines = [
            "# HELP fleet_proxy_worker_up Whether each worker process is running.",
            "# TYPE fleet_proxy_worker_up gauge",
            *(
                f'fleet_proxy_worker_up{{worker="{index}"}} {int(process.is_alive())}'
                for index, process in sorted(processes.items())
            ),
            "# HELP fleet_proxy_worker_restarts_total Worker processes restarted.",
            "# TYPE fleet_proxy_worker_restarts_total counter",
            f"fleet_proxy_worker_restarts_total {restarts()}",
        ]
        return "\n".join(lines) + "\n"

    host, port = settings.metrics
    server = ProbeServer(host, port, healthy=alive, ready=alive, metrics=metrics).start()
    LOG.info("workers' health on http://%s:%d", *server.address)
    return server


def _worker(index: int, settings: ProxySettings, key: bytes, sock: socket.socket) -> None:
    """One worker process: a whole proxy on ``sock`` until SIGTERM."""
    logging.basicConfig(
        level=settings.log_level,
        format=f"%(asctime)s %(levelname)s %(name)s[worker {index}]: %(message)s",
    )
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda _signum, _frame: stop.set())
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent stops the workers
    with open_transport(f"fleet_proxy_{index}") as transport, Proxy(settings, key, transport, sock):
        while not stop.wait(1.0):
            pass
    LOG.info("worker %d stopped", index)

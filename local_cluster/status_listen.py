"""Print every ``/fleet/controller_status`` as one JSON line until SIGTERM, as a client of the
node's discovery server: the listener of the real-node adaptive tests.

    python -m local_cluster.status_listen

Run in a child process with :func:`local_cluster.node_discovery.client_env` for the same
reason as :mod:`local_cluster.odometry_feed`: Fast DDS loads its XML profiles once per process,
so a test session that already made a loopback participant cannot make a discovery-server
client, and a session whose first participant was such a client breaks its later loopback ones.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any


def spawn() -> subprocess.Popen[str]:
    """Start this listener as a child process, a client of the node's discovery server; its
    stdout carries one JSON line per status."""
    from local_cluster import node_discovery

    return subprocess.Popen(
        [sys.executable, "-m", "local_cluster.status_listen"],
        env=node_discovery.client_env(os.environ),
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        text=True,
    )


@contextmanager
def listening(on_status: Callable[[dict[str, Any]], None]) -> Iterator[None]:
    """While the block runs, call ``on_status`` (on a reader thread) with every status the
    :func:`spawn`ed listener prints, with the monotonic time it came under ``"at"``."""
    listener = spawn()

    def read() -> None:
        assert listener.stdout is not None
        for line in listener.stdout:
            on_status({**json.loads(line), "at": time.monotonic()})

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        yield
    finally:
        listener.terminate()
        listener.wait(timeout=30)
        reader.join(timeout=5)


def main() -> int:
    from cnmpc_fleet.ros import open_transport
    from cnmpc_fleet.ros.fleet_msgs import ControllerStatus

    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    lock = threading.Lock()

    def on_status(msg: Any) -> None:
        line = json.dumps(
            {
                "controller": str(msg.controller_id),
                "generation": int(msg.generation),
                "p95": float(msg.solve_time_p95),
                "deadline_misses": int(msg.deadline_misses),
                "solves": int(msg.solves),
            }
        )
        with lock:
            sys.stdout.write(line + "\n")
            sys.stdout.flush()

    transport = open_transport("status_listen")
    transport.subscribe("/fleet/controller_status", ControllerStatus, on_status)
    try:
        stop.wait()
    finally:
        transport.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

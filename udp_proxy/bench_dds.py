"""The ``dds-baseline`` mode of `fleet bench proxy`: the DDS round trip alone, no proxy.

This process publishes ``/uav<i>/odometry`` for every agent, round robin at the load's rate
(the proxy's half of the traffic), and the same DDS echo controller as the ``dds`` mode (a
child process) answers each one on ``/uav<i>/command``. The round trip is the time from
publishing to this process's callback for the answer: what the transport costs at this load
before the proxy does anything, measured in the same run as the ``dds`` mode.
"""

from __future__ import annotations

import threading
import time
from typing import Any

from cnmpc_fleet.bench.report import summary
from cnmpc_fleet.contracts import agent_topic
from cnmpc_fleet.ros import topics
from cnmpc_fleet.ros.fleet_msgs import AttitudeThrustCommand
from cnmpc_fleet.ros.msgs import Header, Odometry, Time
from cnmpc_fleet.ros.transport import open_transport
from udp_proxy.bench_agents import WARMUP_LIMIT_S, Load, rounded_summary


def measure_dds_baseline(load: Load) -> dict[str, Any]:
    """Drive the echo controller from this process; return the bench's figures."""
    answered: dict[int, int] = {}
    """sent_ns of each answered odometry -> arrival ns"""
    lock = threading.Lock()

    def on_command(msg: AttitudeThrustCommand) -> None:
        arrival = time.time_ns()
        with lock:
            answered[msg.odometry_stamp.to_ns()] = arrival

    with open_transport("bench_dds_driver") as transport:
        publishers = [
            transport.publisher(agent_topic(agent, "odometry"), Odometry, topics.STREAM_PUBLISHER)
            for agent in range(1, load.agents + 1)
        ]
        for agent in range(1, load.agents + 1):
            transport.subscribe(
                agent_topic(agent, "command"),
                AttitudeThrustCommand,
                on_command,
                topics.STREAM_SUBSCRIBER,
            )
        _paced(publishers, load, WARMUP_LIMIT_S, until=lambda: len(answered) >= load.agents)
        _paced(publishers, load, load.warmup)
        cpu = time.process_time()
        start = time.perf_counter()
        sent = _paced(publishers, load, load.seconds)
        achieved = time.perf_counter() - start
        cpu = time.process_time() - cpu
        time.sleep(0.5)
        with lock:
            trips = [(answered[s] - s) / 1e3 for s in sent if s in answered]
    return {
        "frames": len(sent),
        "lost": len(sent) - len(trips),
        "achieved_rate_hz": round(len(sent) / achieved / load.agents, 2),
        "round_trip_us": rounded_summary(summary(trips)),
        "proxy_us": rounded_summary(summary([])),
        "cpu_ms_per_1000_frames": round(cpu * 1e6 / max(len(sent), 1), 3),
    }


def _paced(publishers: list[Any], load: Load, seconds: float, until: Any = None) -> list[int]:
    """Publish one odometry every 1/(agents x rate) s; return the send stamps [ns]."""
    interval = 1.0 / (load.agents * load.rate)
    sent: list[int] = []
    start = time.monotonic()
    turn = 0
    while not (until is not None and until()):
        if time.monotonic() >= start + seconds:
            if until is not None:
                raise RuntimeError(f"the DDS echo controller never answered in {seconds:.0f} s")
            break
        stamp = time.time_ns()
        msg = Odometry(header=Header(stamp=Time.from_ns(stamp), frame_id="world"))
        publishers[turn % len(publishers)].publish(msg)
        sent.append(stamp)
        turn += 1
        time.sleep(max(0.0, start + turn * interval - time.monotonic()))
    return sent

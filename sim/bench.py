"""`fleet bench sim`: how many times faster than real time the swarm simulation runs.

Two measurements per swarm size, both flying every agent:

* ``physics``: MuJoCo, rotor dynamics and the vectorised attitude controller only, agents
  hovering at 1 m;
* ``full``: the whole `SwarmRunner` (failsafes, odometry at 50 Hz, separation and
  trajectory recording at physics rate) with real UDP sockets on 127.0.0.1 to an in-process
  stand-in controller that answers every odometry frame with a hover command. The
  stand-in's own time is measured and reported apart (``full_sim_only``), since in
  deployment the controller runs elsewhere.

The real-time factor is simulated seconds per wall second. Other processes on the machine
inflate the wall time, so the load average at the start is part of the result.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import socket
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from cnmpc_fleet.bench.report import print_table, write_json
from cnmpc_fleet.cli_support.argtypes import bounded_float, int_list
from sim.attitude import AttitudeController
from sim.recorder import Recorder
from sim.runner import SimConfig, SwarmRunner
from sim.standin import pd_answer
from sim.swarm import Grid, Swarm
from sim.udp import UdpLinks
from udp_proxy.wire import (
    FrameType,
    OdometryFrame,
    Receiver,
    SequenceCounter,
    encode,
)

DEFAULT_COUNTS = (10, 21, 50, 100)
BENCH_KEY = bytes(range(32))
HOVER_HEIGHT = 1.0


def run(
    counts: Iterable[int],
    seconds: float,
    out_dir: Path | None,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Measure both real-time factors and the join/leave costs for each swarm size.

    Writes ``out_dir/bench-sim.json`` (with the machine's description) when ``out_dir`` is
    given, and returns the result with its ``path``.
    """
    report = progress or (lambda _message: None)
    config = SimConfig()
    load_at_start = [round(value, 2) for value in os.getloadavg()]
    results = []
    for count in counts:
        report(f"{count} agents: physics only ...")
        physics = _time_physics(count, seconds, config)
        report(f"{count} agents: full loop over UDP, then join/leave costs ...")
        full, responder = _time_full_loop(count, seconds)
        results.append(
            {
                "agents": count,
                "sim_seconds": seconds,
                "physics_rtf": round(seconds / physics, 2),
                "full_rtf": round(seconds / full, 2),
                "full_sim_only_rtf": round(seconds / max(full - responder, 1e-9), 2),
                "full_step_us": round(full / (seconds * config.physics_rate) * 1e6, 1),
                "join_leave": join_leave_costs(count, config),
            }
        )
        report(json.dumps(results[-1]))
    result: dict[str, Any] = {
        "physics_rate_hz": config.physics_rate,
        "odometry_rate_hz": config.odometry_rate,
        "load_average_at_start": load_at_start,
        "results": results,
    }
    if out_dir is not None:
        result["path"] = str(write_json(result, out_dir, "bench-sim"))
    return result


def _hovering_swarm(count: int, capacity: int, config: SimConfig) -> Swarm:
    """Return a swarm of ``capacity`` slots with agents 1..count hovering at 1 m."""
    grid = Grid(config.spacing, max(1, math.ceil(math.sqrt(capacity))))
    swarm = Swarm(capacity, grid, config.physics_rate)
    for agent_id in range(1, count + 1):
        x, y = grid.position(agent_id)
        swarm.activate(agent_id, (x, y, HOVER_HEIGHT), rotor_thrust=swarm.hover_rotor_thrust)
    return swarm


def _time_hover(swarm: Swarm, steps: int) -> float:
    """Step a swarm under the attitude controller holding level hover; return the wall time."""
    controller = AttitudeController()
    setpoints = np.zeros((swarm.capacity, 4))
    setpoints[:, 3] = 9.81
    armed = swarm.active.copy()
    start = time.perf_counter()
    for _ in range(steps):
        state = swarm.sense()
        swarm.actuate(
            controller.rotor_thrusts(state.rotations, state.angular_velocities, setpoints, armed)
        )
    return time.perf_counter() - start


def _time_physics(count: int, seconds: float, config: SimConfig) -> float:
    swarm = _hovering_swarm(count, count, config)
    return _time_hover(swarm, round(seconds * config.physics_rate))


def join_leave_costs(count: int, config: SimConfig, steps: int = 1000) -> dict[str, float]:
    """Measure both ways of letting agents join and leave a running swarm of ``count``.

    Parking: the extra physics time per step of each parked slot, and the time of one
    join plus one leave. Recompiling: the time `Swarm.ensure_capacity` takes to recompile
    the model for one agent more than it holds (it grows the capacity by half, carrying the
    state over), during which the loop stalls.
    """
    dense = _hovering_swarm(count, count, config)
    spare = _hovering_swarm(count, 2 * count, config)
    dense_time, spare_time = _time_hover(dense, steps), _time_hover(spare, steps)
    start = time.perf_counter()
    for _ in range(100):
        spare.activate(count + 1)
        spare.deactivate(count + 1)
    join_leave = (time.perf_counter() - start) / 100
    start = time.perf_counter()
    dense.ensure_capacity(count + 1)
    recompile = time.perf_counter() - start
    return {
        "parked_slot_us_per_step": round((spare_time - dense_time) / steps / count * 1e6, 3),
        "join_and_leave_us": round(join_leave * 1e6, 1),
        "recompile_ms": round(recompile * 1e3, 1),
    }


class HoverResponder:
    """A stand-in controller on 127.0.0.1: answers each odometry frame with a command that
    holds the agent 1 m above where it first reported."""

    def __init__(self, key: bytes):
        self._key = key
        self._socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._socket.bind(("127.0.0.1", 0))
        self._socket.setblocking(False)
        self._receiver = Receiver(key, expect=frozenset({FrameType.ODOMETRY, FrameType.HELLO}))
        self._sequence = SequenceCounter(1)
        self._targets: dict[int, tuple[float, float, float]] = {}
        self.busy = 0.0

    @property
    def address(self) -> tuple[str, int]:
        """Return where the agents should send their frames."""
        host, port = self._socket.getsockname()[:2]
        return str(host), int(port)

    def serve(self) -> None:
        """Answer every frame waiting, timing itself."""
        start = time.perf_counter()
        while True:
            try:
                data, sender = self._socket.recvfrom(2048)
            except OSError:
                break
            frame = self._receiver.accept(data)
            if isinstance(frame, OdometryFrame):
                self._socket.sendto(self._command(frame), sender)
        self.busy += time.perf_counter() - start

    def _command(self, frame: OdometryFrame) -> bytes:
        x, y, _ = frame.position
        target = self._targets.setdefault(frame.agent_id, (x, y, HOVER_HEIGHT))
        answer = pd_answer(frame, target, self._sequence.take(), time.time_ns(), 1, "bench-hover")
        return encode(answer, self._key)

    def close(self) -> None:
        """Close the socket."""
        self._socket.close()


def _time_full_loop(count: int, seconds: float) -> tuple[float, float]:
    responder = HoverResponder(BENCH_KEY)
    config = SimConfig(columns=max(1, math.ceil(math.sqrt(count))))
    runner = SwarmRunner(
        config, range(1, count + 1), UdpLinks(responder.address), BENCH_KEY, Recorder(count)
    )
    try:
        start = time.perf_counter()
        for _ in range(round(seconds * config.physics_rate)):
            runner.step()
            responder.serve()
        wall = time.perf_counter() - start
    finally:
        runner.close()
        responder.close()
    return wall, responder.busy


def table_rows(result: dict[str, Any]) -> list[list[Any]]:
    """Return one table row per swarm size, in the order of `TABLE_COLUMNS`."""
    rows = []
    for row in result["results"]:
        costs = row["join_leave"]
        rows.append(
            [
                row["agents"],
                row["physics_rtf"],
                row["full_rtf"],
                row["full_sim_only_rtf"],
                row["full_step_us"],
                costs["parked_slot_us_per_step"],
                costs["join_and_leave_us"],
                costs["recompile_ms"],
            ]
        )
    return rows


TABLE_COLUMNS = (
    "agents",
    "physics RTF",
    "full RTF",
    "full, sim only RTF",
    "us/step",
    "parked us/step",
    "join+leave us",
    "recompile ms",
)


def add_bench(subparsers: Any) -> None:
    """Register ``sim`` under ``fleet bench`` (``subparsers`` of the bench parser)."""
    parser = subparsers.add_parser("sim", help="real-time factor of the swarm simulation")
    parser.add_argument(
        "--agents",
        type=int_list(1, 10_000),
        default=[10, 21, 50, 100],
        metavar="N[,N...]",
        help="swarm sizes, comma-separated (default 10,21,50,100)",
    )
    parser.add_argument(
        "--seconds",
        type=bounded_float(0.0, 3600.0, low_open=True),
        default=5.0,
        metavar="T",
        help="simulated seconds per measurement",
    )
    parser.add_argument(
        "--out", type=Path, default=Path("results"), metavar="DIR", help="where bench-sim.json goes"
    )
    parser.set_defaults(func=_main)


def _main(args: argparse.Namespace) -> int:
    result = run(args.agents, args.seconds, args.out, lambda line: print(line, flush=True))
    print_table(
        f"fleet bench sim: simulated seconds per wall second, {result['physics_rate_hz']:.0f} Hz "
        f"physics, load average at start {result['load_average_at_start'][0]}",
        TABLE_COLUMNS,
        table_rows(result),
    )
    print(f"result: {result['path']}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark standalone: ``python -m sim.bench --agents 10,21``."""
    parser = argparse.ArgumentParser(prog="sim.bench")
    add_bench(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["sim", *(sys.argv[1:] if argv is None else argv)])
    return int(args.func(args))


if __name__ == "__main__":
    raise SystemExit(main())

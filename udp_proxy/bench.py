"""`fleet bench proxy`: the latency, CPU and loss the proxy adds, at 100 agents x 50 Hz.

A synthetic agent side (`bench_agents`, a child process: 100 UDP sockets on 127.0.0.1, each
sending authenticated odometry at 50 Hz, evenly staggered) talks to each server in turn:

* ``echo``: a bare UDP echo (receive, send the bytes back; no decoding, no ROS): the
  baseline of the kernel's loopback, the sockets and Python, measured in the same run;
* ``loopback``: the real `Proxy` with the ROS boundary closed in-process
  (`LoopbackTransport`): publishing ``/uav<i>/odometry`` calls an echo controller that
  publishes ``/uav<i>/command`` back on the same thread. This times the proxy's own work
  (decode, link state, translation, routing, encode, send) and is what the targets apply to;
* ``dds-baseline``: no proxy and no UDP: this process publishes the odometry on DDS and the
  DDS echo controller answers (`bench_dds`), the transport's own round trip at this load;
* ``dds-sharded``: as ``dds``, but `fleet proxy --workers 2` (`workers`): two proxy
  processes on the one port, each agent steered to one of them by its id; CPU is the sum
  of both workers';
* ``dds``: the real `Proxy` on rclpy (Fast DDS) and a DDS echo controller in another
  process: adds what the middleware costs (a DDS write and take per message each way, the
  transport's dispatch thread, a third process on the same cores). A property of the
  transport, not the proxy.

``--storm RATE`` measures every (mode, count) twice in one run, without and then with a
storm of hostile datagrams at RATE per second from another process (`storm_side`: forged
tags on real agent ids, frames under another key, garbage), so the table shows what a storm
does to legitimate agents' latency and loss, each pair measured minutes apart at most.

``--agents 21,50,100`` measures every mode at each count in one run (JSON, table and a PNG
of latency and loss against the count), which shows where a mode stops keeping up.

Per odometry frame the agent side records the round trip (the kernel's arrival stamp of the
answer minus the frame's ``sent_ns``) and, from the command frame, the proxy's own time
``sent_ns - odom_received_ns`` (its kernel receive stamp to the command's stamp: receive ->
publish -> command -> send). CPU is the server process's CPU time over the measured window,
per 1000 odometry frames sent in it (each answered by one command unless lost). Loss is the
count of odometry frames sent in the window that no answer ever came back for.
"""

from __future__ import annotations

import argparse
import contextlib
import multiprocessing
import multiprocessing.connection
import os
import socket
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

from cnmpc_fleet.bench.report import print_table, write_json
from cnmpc_fleet.cli_support.argtypes import bounded_float, choice_list, int_list
from cnmpc_fleet.contracts import ASSIGNMENT_TOPIC, agent_topic
from cnmpc_fleet.ros import topics
from cnmpc_fleet.ros.fleet_msgs import Assignment, AttitudeThrustCommand, ControllerAssignment
from cnmpc_fleet.ros.msgs import Odometry
from cnmpc_fleet.ros.transport import Transport, open_transport
from udp_proxy.bench_agents import BENCH_KEY, Load, agent_side, storm_side
from udp_proxy.bench_dds import measure_dds_baseline
from udp_proxy.link_state import Address
from udp_proxy.loopback_transport import LoopbackTransport
from udp_proxy.proxy import Proxy
from udp_proxy.settings import ProxySettings

MODES = ("echo", "loopback", "dds-baseline", "dds", "dds-sharded")
SHARDS = 2
"""Worker processes of the ``dds-sharded`` mode (`fleet proxy --workers 2`)."""
BASELINES = ("echo", "dds-baseline")
"""Modes without a proxy: their round trip is what the proxy modes are compared with."""
TARGET_P99_US = 1000.0
CONTROLLER = "bench-echo"


def run(
    loads: Sequence[Load],
    modes: Sequence[str],
    out_dir: Path | None,
    progress: Callable[[str], None],
    storm: float = 0.0,
) -> dict[str, Any]:
    """Measure every mode at every load; write ``bench-proxy.json`` (and a PNG) to ``out_dir``.

    The targets apply to the loopback mode at the largest load (100 agents by default).
    """
    result: dict[str, Any] = {
        "loads": [asdict(load) for load in loads],
        "load_average_at_start": [round(v, 2) for v in os.getloadavg()],
        "target_p99_us": TARGET_P99_US,
        "storm_rate": storm,
        "runs": [],
    }
    for load in loads:
        for mode in modes:
            storms = (0.0, storm) if storm > 0 and mode != "dds-baseline" else (0.0,)
            for storm_rate in storms:
                progress(
                    f"{mode}: {load.agents} agents x {load.rate:g} Hz for {load.seconds:g} s, "
                    f"storm {storm_rate:g}/s ..."
                )
                measured = measure(mode, load, storm_rate)
                figures = {"mode": mode, "agents": load.agents, "storm": storm_rate, **measured}
                result["runs"].append(figures)
                progress(f"{mode}: {figures}")
    largest = max(load.agents for load in loads)
    target_run = _find(result, "loopback", largest)
    if target_run is not None:
        result["targets_met"] = (
            target_run["proxy_us"]["p99"] < TARGET_P99_US and target_run["lost"] == 0
        )
    if out_dir is not None:
        result["path"] = str(write_json(result, out_dir, "bench-proxy"))
        if len(loads) > 1:
            result["plot"] = str(plot(result, out_dir / "bench-proxy.png"))
    return result


def _find(result: dict[str, Any], mode: str, agents: int) -> dict[str, Any] | None:
    return next(
        (
            r
            for r in result["runs"]
            if r["mode"] == mode and r["agents"] == agents and not r.get("storm")
        ),
        None,
    )


def plot(result: dict[str, Any], path: Path) -> Path:
    """Plot the proxy's own p50/p99 time and the loss against the number of agents."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (latency, loss) = plt.subplots(1, 2, figsize=(11, 4.2))
    for mode in dict.fromkeys(r["mode"] for r in result["runs"]):
        runs = sorted((r for r in result["runs"] if r["mode"] == mode), key=lambda r: r["agents"])
        agents = [r["agents"] for r in runs]
        key = "round_trip_us" if mode in BASELINES else "proxy_us"
        (line,) = latency.plot(agents, [r[key]["p99"] for r in runs], "o-", label=f"{mode} p99")
        latency.plot(agents, [r[key]["median"] for r in runs], "o--", color=line.get_color(),
                     label=f"{mode} median")  # fmt: skip
        loss.plot(agents, [100 * r["lost"] / max(r["frames"], 1) for r in runs], "o-", label=mode)
    latency.axhline(TARGET_P99_US, color="grey", linestyle=":", label="target p99")
    latency.set(yscale="log", xlabel="agents (50 Hz both ways)", ylabel="time in the proxy [us]")
    latency.set_title("time in the proxy (baselines: their round trip)")
    loss.set(xlabel="agents (50 Hz both ways)", ylabel="odometry frames unanswered [%]")
    loss.set_title("loss")
    for axes in (latency, loss):
        axes.grid(True, alpha=0.3)
        axes.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


DDS_MODES = ("dds-baseline", "dds", "dds-sharded")
"""Modes whose controller side is the DDS echo controller in a process of its own."""


def measure(mode: str, load: Load, storm: float = 0.0) -> dict[str, Any]:
    """Run the agent side against one server (under a storm of ``storm`` hostile datagrams
    per second if above 0); return its figures."""
    with _echo_controller_process(mode, load.agents):
        if mode == "dds-baseline":
            return measure_dds_baseline(load)
        return _measure_udp(mode, load, storm)


@contextlib.contextmanager
def _echo_controller_process(mode: str, agents: int) -> Iterator[None]:
    """Run the DDS echo controller for the DDS modes while the body runs."""
    if mode not in DDS_MODES:
        yield
        return
    process = multiprocessing.get_context("spawn").Process(
        target=dds_echo_controller, args=(agents,)
    )
    process.start()
    try:
        yield
    finally:
        process.terminate()
        process.join(timeout=30)


def _measure_udp(mode: str, load: Load, storm: float = 0.0) -> dict[str, Any]:
    """Drive one server with the synthetic agents (a child process) over UDP, and with a
    storm process beside them when ``storm`` > 0."""
    context = multiprocessing.get_context("spawn")
    server = _start_server(mode, load)
    ours, theirs = context.Pipe()
    agents = context.Process(target=agent_side, args=(theirs, server.address, load, mode))
    stop_storm = context.Event()
    storm_process = context.Process(target=storm_side, args=(server.address, storm, stop_storm))
    if storm > 0:
        storm_process.start()
    agents.start()
    try:
        _expect(ours, "measuring")
        cpu = server.cpu_seconds()
        _expect(ours, "done")
        cpu = server.cpu_seconds() - cpu
        figures: dict[str, Any] = ours.recv()
    finally:
        agents.join(timeout=30)
        if storm > 0:
            stop_storm.set()
            storm_process.join(timeout=30)
        server.close()
    figures["cpu_ms_per_1000_frames"] = round(cpu * 1e6 / max(figures["frames"], 1), 3)
    return figures


def _expect(connection: multiprocessing.connection.Connection, word: str) -> None:
    if not connection.poll(300):
        raise RuntimeError(f"the agent side never said {word!r}")
    message = connection.recv()
    if message != word:
        raise RuntimeError(f"the agent side said {message!r}, expected {word!r}")


class _Server:
    """What `measure` needs of a server: where it listens, its CPU time, how to stop it."""

    def __init__(
        self,
        address: Address,
        close: Callable[[], None],
        cpu_seconds: Callable[[], float] = time.process_time,
    ) -> None:
        self.address = address
        self.close = close
        self.cpu_seconds = cpu_seconds


def _start_server(mode: str, load: Load) -> _Server:
    if mode == "echo":
        return _start_echo()
    if mode == "dds-sharded":
        return _start_sharded()
    settings = ProxySettings(("127.0.0.1", 0), None, None, "bench")
    transport: Transport
    if mode == "loopback":
        transport = LoopbackTransport("bench_proxy")
        _echo_controller(transport, load.agents)
    else:
        transport = open_transport("bench_proxy")
    proxy = Proxy(settings, BENCH_KEY, transport).start()

    def close() -> None:
        proxy.close()
        transport.close()

    return _Server(proxy.address, close)


def _start_sharded() -> _Server:
    """`run_workers` in a spawned child (it forks the workers, which must not inherit DDS)."""
    context = multiprocessing.get_context("spawn")
    ours, theirs = context.Pipe()
    supervisor = context.Process(target=_sharded_supervisor, args=(theirs,))
    supervisor.start()
    if not ours.poll(120):
        raise RuntimeError("the sharded proxy never bound its sockets")
    address: Address = ours.recv()
    pids = [ours.recv() for _ in range(SHARDS)]

    def close() -> None:
        ours.send("stop")
        supervisor.join(timeout=30)

    return _Server(address, close, lambda: sum(_process_cpu(pid) for pid in pids))


def _sharded_supervisor(connection: multiprocessing.connection.Connection) -> None:
    from udp_proxy.workers import run_workers

    stop = threading.Event()

    def stop_when_told() -> None:
        connection.recv()
        stop.set()

    threading.Thread(target=stop_when_told, daemon=True).start()
    settings = ProxySettings(("127.0.0.1", 0), None, None, "bench", workers=SHARDS)
    run_workers(
        settings,
        BENCH_KEY,
        stop,
        on_start=lambda _index, pid: connection.send(pid),
        on_bound=connection.send,
    )


def _process_cpu(pid: int) -> float:
    """Return a process's user + system CPU seconds, from /proc."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _start_echo() -> _Server:
    """A bare UDP echo on its own thread, as the proxy's receive loop runs on one."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.2)
    stop = threading.Event()

    def serve() -> None:
        while not stop.is_set():
            try:
                data, sender = sock.recvfrom(2048)
            except TimeoutError:
                continue
            sock.sendto(data, sender)

    thread = threading.Thread(target=serve, name="bench-echo", daemon=True)
    thread.start()

    def close() -> None:
        stop.set()
        thread.join(timeout=5)
        sock.close()

    host, port = sock.getsockname()[:2]
    return _Server((str(host), int(port)), close)


def _echo_controller(transport: Transport, agents: int) -> list[Any]:
    """Answer each odometry message with a hover command, as a CNMPC would (no solving)."""
    transport.publisher(ASSIGNMENT_TOPIC, Assignment, topics.ASSIGNMENT_QOS).publish(
        Assignment(
            generation=1,
            fleet="bench",
            controllers=[ControllerAssignment(CONTROLLER, list(range(1, agents + 1)), 1)],
        )
    )
    handles: list[Any] = []
    for agent in range(1, agents + 1):
        publisher = transport.publisher(
            agent_topic(agent, "command"), AttitudeThrustCommand, topics.STREAM_PUBLISHER
        )

        def answer(msg: Odometry, agent: int = agent, publisher: Any = publisher) -> None:
            publisher.publish(
                AttitudeThrustCommand(
                    agent_id=agent,
                    controller_id=CONTROLLER,
                    generation=1,
                    odometry_stamp=msg.header.stamp,
                    thrust=9.81,
                )
            )

        handles.append(
            transport.subscribe(
                agent_topic(agent, "odometry"), Odometry, answer, topics.STREAM_SUBSCRIBER
            )
        )
    return handles


def dds_echo_controller(agents: int) -> None:
    """Child process of the ``dds`` mode: the echo controller as a DDS node of its own."""
    with open_transport("bench_echo_controller") as transport:
        _echo_controller(transport, agents)
        threading.Event().wait()


# --- command line ---------------------------------------------------------------------------

TABLE_COLUMNS = (
    "server",
    "agents",
    "storm /s",
    "frames",
    "lost",
    "rate Hz",
    "RTT median us",
    "RTT p99 us",
    "proxy median us",
    "proxy p99 us",
    "CPU ms/1000",
)


def table_rows(result: dict[str, Any]) -> list[list[Any]]:
    """Return one row per mode, in the order of `TABLE_COLUMNS`."""
    rows = []
    for figures in result["runs"]:
        rows.append(
            [
                figures["mode"],
                figures["agents"],
                figures.get("storm", 0),
                figures["frames"],
                figures["lost"],
                figures["achieved_rate_hz"],
                figures["round_trip_us"]["median"],
                figures["round_trip_us"]["p99"],
                figures["proxy_us"]["median"],
                figures["proxy_us"]["p99"],
                figures["cpu_ms_per_1000_frames"],
            ]
        )
    return rows


def add_bench(subparsers: Any) -> None:
    """Register ``proxy`` under ``fleet bench`` (``subparsers`` of the bench parser)."""
    parser = subparsers.add_parser("proxy", help="latency, CPU and loss the UDP proxy adds")
    defaults = Load()
    parser.add_argument(
        "--agents",
        type=int_list(1, 1000),
        default=[defaults.agents],
        metavar="N[,N...]",
        help="synthetic agents; several: measure every mode at each",
    )
    parser.add_argument(
        "--rate",
        type=bounded_float(0.0, 1000.0, low_open=True),
        default=defaults.rate,
        metavar="HZ",
        help="odometry per agent",
    )
    parser.add_argument(
        "--seconds",
        type=bounded_float(0.0, 3600.0, low_open=True),
        default=defaults.seconds,
        metavar="T",
        help="measured per server",
    )
    parser.add_argument(
        "--modes",
        type=choice_list(MODES),
        default=list(MODES),
        help=f"servers to measure, comma-separated, of {', '.join(MODES)}",
    )
    parser.add_argument(
        "--storm",
        type=bounded_float(0.0, 1e6),
        default=0.0,
        metavar="RATE",
        help="also measure each mode under a storm of RATE hostile datagrams/s (0: off)",
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=Path("results"),
        metavar="DIR",
        help="where bench-proxy.json goes",
    )
    parser.set_defaults(func=_main)


def _main(args: argparse.Namespace) -> int:
    loads = [Load(count, args.rate, args.seconds) for count in args.agents]
    result = run(
        loads, args.modes, args.out, lambda line: print(line, flush=True), storm=args.storm
    )
    print_table(
        f"fleet bench proxy: {','.join(map(str, args.agents))} agents x {args.rate:g} Hz, "
        f"{args.seconds:g} s per "
        f"server, load average at start {result['load_average_at_start'][0]}",
        TABLE_COLUMNS,
        table_rows(result),
    )
    if "targets_met" in result:
        print(
            f"loopback proxy at {max(args.agents)} agents: p99 < {TARGET_P99_US:.0f} us, no loss: "
            f"{result['targets_met']}"
        )
    print(f"result: {result['path']}" + (f", plot: {result['plot']}" if "plot" in result else ""))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark standalone: ``python -m udp_proxy.bench --modes echo,loopback``."""
    parser = argparse.ArgumentParser(prog="udp_proxy.bench")
    add_bench(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["proxy", *(sys.argv[1:] if argv is None else argv)])
    return int(args.func(args))


if __name__ == "__main__":
    raise SystemExit(main())

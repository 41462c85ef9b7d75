"""`fleet sim`: fly N simulated Crazyflies that talk to a proxy over the UDP tunnel.

Wired into the `fleet` console script through `add_subcommand(subparsers)`. Settings are read
in one place (`SimSettings.from_args`), logged at start, and refused with a one-line message
naming the flag and its allowed range.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import signal
import sys
import threading
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from cnmpc_fleet.cli_support.errors import fail
from cnmpc_fleet.spec.model import NmpcSpec
from sim.agent import AgentStats
from sim.control import ControlServer
from sim.plot import plot_record
from sim.recorder import Recorder
from sim.runner import SimConfig, SimConfigError, SwarmRunner, run_paced
from sim.udp import UdpLinks
from udp_proxy.wire import LinkKeyError, load_key

LOG = logging.getLogger("fleet.sim")
IGNORED_REASONS = tuple(field.name for field in fields(AgentStats))
PROG = "fleet sim"


def add_subcommand(subparsers: Any) -> None:
    """Register ``sim`` on the ``fleet`` parser."""
    parser = subparsers.add_parser(
        "sim",
        help="simulate a Crazyflie swarm that talks to the proxy over UDP",
        description="Fly agents 1..N in MuJoCo; each sends authenticated odometry to the "
        "proxy and flies the commands it gets back, with the onboard failsafe (hold, land) "
        "when they stop. Agents join and leave through --control-port (sim/README.md).",
    )
    parser.add_argument(
        "--agents",
        type=int,
        required=True,
        metavar="N",
        help="agents flying from the start, numbered 1..N",
    )
    parser.add_argument(
        "--proxy",
        required=True,
        metavar="HOST:PORT",
        help="UDP address of the proxy, e.g. 127.0.0.1:9000",
    )
    parser.add_argument(
        "--key",
        type=Path,
        metavar="FILE",
        help="link key file (default: $FLEET_LINK_KEY_FILE, $FLEET_LINK_KEY)",
    )
    parser.add_argument("--record", type=Path, metavar="OUT.npz", help="write the flight record")
    parser.add_argument("--plot", type=Path, metavar="OUT.png", help="write a plot of the flight")
    parser.add_argument(
        "--speed",
        type=float,
        default=1.0,
        metavar="S",
        help="simulated seconds per wall second; 0 = as fast as possible",
    )
    parser.add_argument(
        "--duration",
        type=float,
        metavar="T",
        help="simulated seconds to run (default: until interrupted)",
    )
    parser.add_argument(
        "--control-port",
        type=int,
        metavar="P",
        help="UDP port on 127.0.0.1 for join/leave/status requests (0: any)",
    )
    defaults = SimConfig()
    parser.add_argument(
        "--physics-rate",
        type=float,
        default=defaults.physics_rate,
        metavar="HZ",
        help="physics and attitude-controller rate",
    )
    parser.add_argument(
        "--control-rate",
        type=float,
        default=defaults.control_rate,
        metavar="HZ",
        help="failsafe and onboard position-loop rate",
    )
    parser.add_argument(
        "--odometry-rate",
        type=float,
        default=defaults.odometry_rate,
        metavar="HZ",
        help="odometry frames per agent per second",
    )
    parser.add_argument(
        "--link-report-rate",
        type=float,
        default=defaults.link_report_rate,
        metavar="HZ",
        help="link reports per agent per second (what the downlink delivered); 0: none",
    )
    parser.add_argument(
        "--record-rate",
        type=float,
        default=defaults.record_rate,
        metavar="HZ",
        help="trajectory samples per second (0: physics rate)",
    )
    parser.add_argument(
        "--spacing",
        type=float,
        default=defaults.spacing,
        metavar="M",
        help="grid spacing of the start positions",
    )
    parser.add_argument(
        "--columns",
        type=int,
        default=0,
        metavar="C",
        help="start positions per grid row (0: square grid for N)",
    )
    parser.add_argument(
        "--capacity",
        type=int,
        default=defaults.capacity,
        metavar="SLOTS",
        help="agent slots compiled up front; more joins recompile",
    )
    parser.add_argument(
        "--log-level",
        default="INFO",
        choices=("DEBUG", "INFO", "WARNING", "ERROR"),
        help="log verbosity (default INFO)",
    )
    parser.set_defaults(func=run)


@dataclass(frozen=True)
class SimSettings:
    """Everything `fleet sim` needs, validated."""

    agents: int
    proxy: tuple[str, int]
    key_file: Path | None
    record: Path | None
    plot: Path | None
    speed: float
    duration: float | None
    control_port: int | None
    config: SimConfig

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> SimSettings:
        """Build and check the settings; raise SimConfigError naming the bad flag."""
        _check(0 <= args.agents <= 10_000, "--agents", "0..10000", args.agents)
        _check(args.speed >= 0 and math.isfinite(args.speed), "--speed", ">= 0", args.speed)
        if args.duration is not None:
            _check(0 < args.duration < math.inf, "--duration", "> 0 s", args.duration)
        if args.control_port is not None:
            _check(0 <= args.control_port <= 65535, "--control-port", "0..65535", args.control_port)
        columns = args.columns or max(1, math.ceil(math.sqrt(max(args.agents, 1))))
        config = SimConfig(
            physics_rate=args.physics_rate,
            control_rate=args.control_rate,
            odometry_rate=args.odometry_rate,
            link_report_rate=args.link_report_rate,
            spacing=args.spacing,
            columns=columns,
            capacity=args.capacity,
            record_rate=args.record_rate,
        )
        try:
            config.validate()
        except SimConfigError as error:
            raise SimConfigError("--" + str(error).replace("_", "-")) from error
        return cls(
            args.agents,
            parse_address(args.proxy),
            args.key,
            args.record,
            args.plot,
            args.speed,
            args.duration,
            args.control_port,
            config,
        )

    def describe(self) -> dict[str, Any]:
        """Return the settings as JSON-ready data, for the start log and the record."""
        data = asdict(self)
        data["proxy"] = f"{self.proxy[0]}:{self.proxy[1]}"
        described: dict[str, Any] = json.loads(json.dumps(data, default=str))
        return described


def _check(condition: bool, flag: str, allowed: str, value: object) -> None:
    if not condition:
        raise SimConfigError(f"{flag}: must be {allowed}, got {value}")


def parse_address(text: str) -> tuple[str, int]:
    """Parse HOST:PORT; raise SimConfigError naming --proxy when it is not one."""
    host, _, port = text.rpartition(":")
    if not host or not port.isdigit() or not 1 <= int(port) <= 65535:
        raise SimConfigError(f"--proxy: must be HOST:PORT with port 1..65535, got {text!r}")
    return ("127.0.0.1" if host == "localhost" else host), int(port)


def run(args: argparse.Namespace) -> int:
    """Run the simulation until --duration or an interrupt; write the record and plot."""
    try:
        settings = SimSettings.from_args(args)
        key = load_key(settings.key_file)
    except (SimConfigError, LinkKeyError) as error:
        fail(PROG, str(error))
    logging.basicConfig(
        level=args.log_level,
        stream=sys.stderr,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
    LOG.info("settings: %s", json.dumps(settings.describe(), sort_keys=True))
    return simulate(settings, key)


def simulate(settings: SimSettings, key: bytes) -> int:
    """Fly the swarm with these settings; return the exit code."""
    bind_host = "127.0.0.1" if settings.proxy[0].startswith("127.") else "0.0.0.0"
    recorder = None
    if settings.record or settings.plot:
        every = settings.config.steps_per(
            settings.config.record_rate or settings.config.physics_rate
        )
        recorder = Recorder(1, trajectory_every=every)
    runner = SwarmRunner(
        settings.config,
        range(1, settings.agents + 1),
        UdpLinks(settings.proxy, bind_host),
        key,
        recorder,
    )
    control = ControlServer(settings.control_port) if settings.control_port is not None else None
    if control is not None:
        LOG.info("control socket on 127.0.0.1:%d (join [ID] | leave ID | status)", control.port)
    stop = threading.Event()
    previous = _stop_on_sigterm(stop)
    try:
        run_paced(
            runner,
            settings.duration,
            settings.speed,
            between_ticks=None if control is None else lambda: control.poll(runner),
            should_stop=stop.is_set,
        )
    except KeyboardInterrupt:
        LOG.info("interrupted")
    finally:
        runner.close()
        if control is not None:
            control.close()
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    _finish(runner, settings)
    return 0


def _stop_on_sigterm(stop: threading.Event) -> Any:
    """Make SIGTERM end the run cleanly (record written); return the handler it replaced."""
    if threading.current_thread() is not threading.main_thread():
        return None
    return signal.signal(signal.SIGTERM, lambda _signum, _frame: stop.set())


def _finish(runner: SwarmRunner, settings: SimSettings) -> None:
    drops = {agent_id: counters.as_dict() for agent_id, counters in runner.drops.items()}
    LOG.info(
        "done at t=%.2f s; dropped frames per agent: %s",
        runner.time,
        {a: sum(c.values()) for a, c in drops.items()},
    )
    recorder = runner.recorder
    if recorder is None:
        return
    arrays = recorder.arrays()
    if settings.record:
        recorder.save(settings.record, drop_arrays(runner), settings.describe())
        LOG.info("record written to %s", settings.record)
    if settings.plot:
        plot_record(arrays, settings.plot, r_safe=NmpcSpec().r_safe)
        LOG.info("plot written to %s", settings.plot)


def drop_arrays(runner: SwarmRunner) -> dict[str, np.ndarray]:
    """Return the per-agent drop and ignored-command counts as arrays for the record."""
    ids = sorted(runner.drops)
    reasons = list(runner.drops[ids[0]].as_dict()) if ids else []
    return {
        "drop_agents": np.array(ids, dtype=int),
        "drop_reasons": np.array(reasons, dtype=str),
        "drop_counts": np.array(
            [list(runner.drops[i].as_dict().values()) for i in ids], dtype=int
        ).reshape(len(ids), len(reasons)),
        "ignored_reasons": np.array(list(IGNORED_REASONS), dtype=str),
        "ignored_commands": np.array(
            [[getattr(runner.ignored[i], name) for name in IGNORED_REASONS] for i in ids],
            dtype=int,
        ).reshape(len(ids), len(IGNORED_REASONS)),
    }

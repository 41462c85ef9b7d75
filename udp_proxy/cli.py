"""`fleet proxy`: the UDP proxy between the agents and the ROS 2 side of the cluster.

Wired into the `fleet` console script through `add_subcommand(subparsers)`; also runs alone
as ``python -m udp_proxy.cli``. Settings are read in one place (`ProxySettings.from_args`),
logged at start, and refused with a one-line message naming the flag.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import os
import signal
import sys
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from cnmpc_fleet.cli_support.errors import OneLineParser, fail
from cnmpc_fleet.cli_support.spec_args import add_spec_arguments
from cnmpc_fleet.command_auth import ENV_COMMAND_KEY, ENV_COMMAND_KEY_FILE
from cnmpc_fleet.ros.transport import open_transport
from udp_proxy.link_state import LinkWindows
from udp_proxy.proxy import Proxy
from udp_proxy.settings import (
    DEFAULT_LISTEN,
    DEFAULT_METRICS,
    ENV_FLEET,
    ENV_LISTEN,
    ENV_METRICS,
    ENV_STATE,
    ENV_WORKERS,
    METRICS_OFF,
    ProxySettings,
    SettingsError,
    default,
)
from udp_proxy.wire import DEFAULT_WINDOW, LinkKeyError, load_key, load_optional_key

LOG = logging.getLogger("fleet.proxy")
PROG = "fleet proxy"
NODE_NAME = "fleet_udp_proxy"


def add_subcommand(subparsers: Any) -> None:
    """Register ``proxy`` on the ``fleet`` parser."""
    parser = subparsers.add_parser(
        "proxy",
        help="bridge the agents' UDP tunnel and the cluster's ROS 2 topics",
        description="Receive authenticated odometry from every agent on one UDP endpoint, "
        "publish it on /uav<i>/odometry, and forward /uav<i>/command from the agent's owner "
        "(the assignment protocol, docs/architecture.md) back to the agent.",
    )
    add_arguments(parser)
    parser.set_defaults(func=run)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the proxy's flags to ``parser``."""
    windows = LinkWindows()
    add = parser.add_argument
    add("--listen", metavar="HOST:PORT", help=f"UDP endpoint (${ENV_LISTEN}, {DEFAULT_LISTEN})")
    add(
        "--key",
        type=Path,
        metavar="FILE",
        help="link key file (default: $FLEET_LINK_KEY_FILE, $FLEET_LINK_KEY)",
    )
    add(
        "--command-key",
        type=Path,
        metavar="FILE",
        help=f"the fleet's command key: forward only commands it verifies "
        f"(${ENV_COMMAND_KEY}_FILE, "
        f"${ENV_COMMAND_KEY}; none: commands are not authenticated)",
    )
    add(
        "--metrics",
        metavar="HOST:PORT",
        help=f"HTTP /metrics and /healthz (${ENV_METRICS}, {DEFAULT_METRICS}; {METRICS_OFF}: none)",
    )
    add("--fleet", metavar="NAME", help=f"take only this fleet's assignments (${ENV_FLEET})")
    add(
        "--link-rate",
        type=float,
        default=default("link_rate"),
        metavar="HZ",
        help="LinkState messages per agent per second",
    )
    add(
        "--max-agent-id",
        type=int,
        default=default("max_agent_id"),
        metavar="N",
        help="highest agent id accepted",
    )
    add(
        "--receive-buffer",
        type=int,
        default=default("receive_buffer"),
        metavar="BYTES",
        help="kernel receive buffer of the UDP socket (SO_RCVBUF)",
    )
    add(
        "--loss-window",
        type=int,
        default=windows.loss,
        metavar="FRAMES",
        help="uplink sequences behind the loss fractions of /uav<i>/link",
    )
    add(
        "--delay-window",
        type=int,
        default=windows.delay,
        metavar="FRAMES",
        help="uplink delay samples behind the median delay",
    )
    add(
        "--reports-window",
        type=int,
        default=windows.reports,
        metavar="REPORTS",
        help="link reports behind the round trip and downlink figures",
    )
    add(
        "--odometry-window",
        type=int,
        default=windows.odometry,
        metavar="FRAMES",
        help="latest odometry frames per agent a command may answer",
    )
    add(
        "--replay-window",
        type=int,
        default=DEFAULT_WINDOW,
        metavar="FRAMES",
        help="sequences per agent and frame type remembered against replays",
    )
    add(
        "--state",
        metavar="FILE",
        help=f"keep routing state and replay floors here across restarts (${ENV_STATE}; none)",
    )
    add(
        "--workers",
        metavar="N",
        help=f"proxy processes on the one port, agents steered by id (${ENV_WORKERS}; 1)",
    )
    add(
        "--state-interval",
        type=float,
        default=default("state_interval"),
        metavar="S",
        help="seconds between saves of the state file",
    )
    add(
        "--instance-failover",
        type=float,
        default=default("instance_failover"),
        metavar="S",
        help="silence of the controller instance driving an agent after which another "
        "instance of that controller takes over (spec.replicas > 1; ~1.5 samplingTime)",
    )
    add(
        "--standby",
        action="store_true",
        help="if another proxy holds --listen, wait warm (ROS endpoints open and discovered) "
        "and take the port over the moment that proxy dies",
    )
    add_spec_arguments(parser, sections=("failsafe",))
    add(
        "--log-level",
        default="INFO",
        choices=("DEBUG", "INFO", "WARNING", "ERROR"),
        help="log verbosity (default INFO)",
    )


def run(args: argparse.Namespace) -> int:
    """Run the proxy until SIGINT or SIGTERM."""
    try:
        settings = ProxySettings.from_args(args, os.environ)
        key = load_key(settings.key_file)
        command_key = load_optional_key(
            settings.command_key_file, os.environ, ENV_COMMAND_KEY, ENV_COMMAND_KEY_FILE
        )
        settings = dataclasses.replace(settings, command_key=command_key)
    except (SettingsError, LinkKeyError) as error:
        fail(PROG, str(error))
    logging.basicConfig(
        level=settings.log_level,
        stream=sys.stderr,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
    LOG.info("settings: %s", settings.describe())
    if command_key is None:
        LOG.warning(
            "no command key (--command-key, $%s): commands from any DDS participant are "
            "forwarded unauthenticated",
            ENV_COMMAND_KEY,
        )
    stop = threading.Event()
    _stop_on_signals(stop)
    if settings.workers > 1:
        from udp_proxy.workers import run_workers

        try:
            return run_workers(settings, key, stop)
        except OSError as error:
            fail(PROG, f"--listen: cannot bind the worker sockets: {error.strerror or error}")
    with open_transport(NODE_NAME) as transport:
        try:
            proxy = Proxy(settings, key, transport)
        except SettingsError as error:
            fail(PROG, str(error))
        with proxy:
            stop.wait()
    LOG.info("stopped")
    return 0


def _stop_on_signals(stop: threading.Event) -> None:
    if threading.current_thread() is threading.main_thread():
        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, lambda _signum, _frame: stop.set())


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``fleet proxy`` standalone: ``python -m udp_proxy.cli --listen 127.0.0.1:9000``."""
    parser = OneLineParser(prog=PROG)
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())

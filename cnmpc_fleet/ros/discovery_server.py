"""`fleet discovery-server`: run Fast DDS's discovery server from the ROS wheels.

In a cluster every ROS pod of a Fleet sets `ROS_DISCOVERY_SERVER=<service>:11811` and finds its
peers through this one server instead of multicast (which pod networks rarely carry). The
wheels ship the binary as `<prefix>/bin/fast-discovery-server`, but it does not find
`libfastrtps.so.2.14` (in `<prefix>/lib`) nor its vendored libraries
(`site-packages/ros_*.libs`) by itself; this wrapper sets `LD_LIBRARY_PATH` to them and `exec`s
the server, so it is the container's process 1 and gets SIGTERM directly.
"""

from __future__ import annotations

import argparse
import os
import sys
import sysconfig
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from cnmpc_fleet.cli_support.errors import fail

BINARY = "fast-discovery-server"
DEFAULT_PORT = 11811


def library_path(prefix: Path, environ: Mapping[str, str]) -> str:
    """Return LD_LIBRARY_PATH with the wheels' library directories in front."""
    site = Path(sysconfig.get_path("purelib", vars={"base": str(prefix)}))
    parts = [str(prefix / "lib"), *sorted(str(p) for p in site.glob("ros_*.libs") if p.is_dir())]
    parts += [p for p in environ.get("LD_LIBRARY_PATH", "").split(os.pathsep) if p]
    return os.pathsep.join(dict.fromkeys(parts))


def server_command(
    prefix: Path, host: str, port: int, server_id: int, environ: Mapping[str, str]
) -> tuple[list[str], dict[str, str]]:
    """Return the argv and environment that run the discovery server on HOST:PORT."""
    binary = prefix / "bin" / BINARY
    argv = [str(binary), "-i", str(server_id), "-l", host, "-p", str(port)]
    env = dict(environ)
    env["LD_LIBRARY_PATH"] = library_path(prefix, environ)
    return argv, env


def parse_listen(value: str) -> tuple[str, int]:
    """Parse HOST:PORT; raise ValueError naming the problem."""
    host, _, port = value.rpartition(":")
    if not host or not port.isdigit() or not 1 <= int(port) <= 65535:
        raise ValueError(f"must be HOST:PORT with a port in 1..65535, got {value!r}")
    return host, int(port)


def add_subcommand(subparsers: Any) -> None:
    """Register ``discovery-server`` on the ``fleet`` parser."""
    parser = subparsers.add_parser(
        "discovery-server",
        help="run the Fast DDS discovery server (ROS_DISCOVERY_SERVER points the nodes at it)",
        description="Exec the wheels' fast-discovery-server with LD_LIBRARY_PATH set.",
    )
    parser.add_argument(
        "--listen",
        default=f"0.0.0.0:{DEFAULT_PORT}",
        metavar="HOST:PORT",
        help=f"UDP address to serve (default 0.0.0.0:{DEFAULT_PORT}, as in a pod)",
    )
    parser.add_argument(
        "--server-id",
        type=int,
        default=0,
        help="this server's position in ROS_DISCOVERY_SERVER (default 0)",
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Replace this process with the discovery server."""
    prog = "fleet discovery-server"
    try:
        host, port = parse_listen(args.listen)
    except ValueError as error:
        fail(prog, f"--listen: {error}")
    if not 0 <= args.server_id <= 255:
        fail(prog, f"--server-id: must be 0..255, got {args.server_id}")
    argv, env = server_command(Path(sys.prefix), host, port, args.server_id, os.environ)
    if not Path(argv[0]).is_file():
        fail(prog, f"{argv[0]} not found: install ros-jazzy-rclpy[fastrtps] into {sys.prefix}")
    sys.stdout.flush()
    os.execve(argv[0], argv, env)
    return 0  # not reached

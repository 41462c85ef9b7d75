"""Entry point of the `fleet` console script."""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence
from types import ModuleType

from cnmpc_fleet import __version__
from cnmpc_fleet.cli_support.errors import OneLineParser
from fleet_app.cli.optional import MissingExtra, optional_module

SUBCOMMANDS: tuple[tuple[str, str], ...] = (
    ("discovery-server", "cnmpc_fleet.ros.discovery_server"),
    ("plan", "fleet_app.cli.plan_cmd"),
    ("crd", "fleet_app.cli.crd_cmd"),
    ("image", "fleet_app.cli.image_cmd"),
    ("operator", "fleet_app.cli.operator_cmd"),
    ("cluster", "fleet_app.cli.cluster_cmd"),
    ("cnmpc", "cnmpc_node.cli"),
    ("calibrate", "cnmpc_node.calibrate"),
    ("proxy", "udp_proxy.cli"),
    ("sim", "sim.cli"),
    ("bench", "fleet_app.cli.bench_cmd"),
    ("demo", "fleet_app.demo.cli"),
    ("experiment", "fleet_app.experiment.cli"),
    ("planner", "mission_planner.cli"),
)
"""Each subcommand's name and the module that registers it, imported only when needed: a pod
runs one subcommand (`fleet cnmpc ...`), and importing all fourteen cost every CNMPC pod's
start 0.17 CPU s more than its own (0.56 against 0.39 s, measured here without MuJoCo, as in
the image), paid while the running controllers fly a migration on the same 2 cores."""
OPTIONAL_EXTRAS = {"sim": "sim"}
"""Subcommands whose module needs an extra the image lacks (they register a stand-in)."""


def _module(name: str, path: str) -> ModuleType | MissingExtra:
    if name in OPTIONAL_EXTRAS:
        return optional_module(path, name, OPTIONAL_EXTRAS[name])
    return importlib.import_module(path)


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """Build the `fleet` parser with every subcommand registered (``only``: just that one)."""
    parser = OneLineParser(prog="fleet", description="Cloud scheduling of CNMPCs for UAV swarms")
    parser.add_argument("--version", action="version", version=f"fleet {__version__}")
    subparsers = parser.add_subparsers(dest="command", required=True, parser_class=OneLineParser)
    for name, path in SUBCOMMANDS:
        if only is None or name == only:
            _module(name, path).add_subcommand(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run one `fleet` subcommand and return its exit code.

    `--ros-args ... [--]` anywhere on the line is ROS's, not ours: it is split off before
    argparse and given to every ROS node the command opens (remapping, `-p name:=value`).
    """
    from cnmpc_fleet.ros.transport import split_ros_args, use_ros_args

    own, ros_args = split_ros_args(sys.argv[1:] if argv is None else argv)
    use_ros_args(ros_args)
    named = own[0] if own and own[0] in dict(SUBCOMMANDS) else None
    args = build_parser(named).parse_args(own)
    return int(args.func(args))


if __name__ == "__main__":
    raise SystemExit(main())

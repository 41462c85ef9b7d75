"""Entry point of the `fleet` console script."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from cnmpc_fleet import __version__
from cnmpc_fleet.cli_support.errors import OneLineParser
from cnmpc_fleet.ros import discovery_server as discovery_cmd
from cnmpc_node import calibrate as calibrate_cmd
from cnmpc_node import cli as cnmpc_cli
from fleet_app.cli import bench_cmd, cluster_cmd, crd_cmd, image_cmd, operator_cmd, plan_cmd
from fleet_app.cli.optional import optional_module
from fleet_app.demo import cli as demo_cli
from fleet_app.experiment import cli as experiment_cli
from mission_planner import cli as planner_cli
from udp_proxy import cli as proxy_cli

sim_cli = optional_module("sim.cli", "sim", "sim")

SUBCOMMANDS = (
    discovery_cmd,
    plan_cmd,
    crd_cmd,
    image_cmd,
    operator_cmd,
    cluster_cmd,
    cnmpc_cli,
    calibrate_cmd,
    proxy_cli,
    sim_cli,
    bench_cmd,
    demo_cli,
    experiment_cli,
    planner_cli,
)


def build_parser() -> argparse.ArgumentParser:
    """Build the `fleet` parser with every subcommand registered."""
    parser = OneLineParser(prog="fleet", description="Cloud scheduling of CNMPCs for UAV swarms")
    parser.add_argument("--version", action="version", version=f"fleet {__version__}")
    subparsers = parser.add_subparsers(dest="command", required=True, parser_class=OneLineParser)
    for module in SUBCOMMANDS:
        module.add_subcommand(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run one `fleet` subcommand and return its exit code.

    `--ros-args ... [--]` anywhere on the line is ROS's, not ours: it is split off before
    argparse and given to every ROS node the command opens (remapping, `-p name:=value`).
    """
    from cnmpc_fleet.ros.transport import split_ros_args, use_ros_args

    own, ros_args = split_ros_args(sys.argv[1:] if argv is None else argv)
    use_ros_args(ros_args)
    args = build_parser().parse_args(own)
    return int(args.func(args))


if __name__ == "__main__":
    raise SystemExit(main())

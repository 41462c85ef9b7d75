"""Entry point of the `fleet` console script."""

from __future__ import annotations

import argparse
from collections.abc import Sequence

from cnmpc_fleet import __version__
from cnmpc_fleet.cli import bench_cmd, cluster_cmd, crd_cmd, operator_cmd, plan_cmd
from cnmpc_fleet.cli.errors import OneLineParser
from cnmpc_fleet.demo import cli as demo_cli
from cnmpc_fleet.experiment import cli as experiment_cli
from cnmpc_node import calibrate as calibrate_cmd
from cnmpc_node import cli as cnmpc_cli
from mission_planner import cli as planner_cli
from sim import cli as sim_cli
from udp_proxy import cli as proxy_cli

SUBCOMMANDS = (
    plan_cmd,
    crd_cmd,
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
    """Run one `fleet` subcommand and return its exit code."""
    args = build_parser().parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":
    raise SystemExit(main())

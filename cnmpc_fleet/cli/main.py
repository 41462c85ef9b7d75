"""Entry point of the `fleet` console script."""

from __future__ import annotations

import argparse
import importlib
from collections.abc import Sequence
from types import ModuleType
from typing import Any

from cnmpc_fleet import __version__
from cnmpc_fleet.cli import bench_cmd, cluster_cmd, crd_cmd, image_cmd, operator_cmd, plan_cmd
from cnmpc_fleet.cli.errors import OneLineParser, fail
from cnmpc_fleet.demo import cli as demo_cli
from cnmpc_node import calibrate as calibrate_cmd
from cnmpc_node import cli as cnmpc_cli
from mission_planner import cli as planner_cli
from udp_proxy import cli as proxy_cli


class _MissingExtra:
    """Stands in for a subcommand whose optional dependencies are not installed.

    The container image leaves out the ``sim`` extra (MuJoCo); `fleet sim` there says so in
    one line instead of the whole CLI failing to import.
    """

    def __init__(self, name: str, extra: str, error: ImportError) -> None:
        self.name, self.extra, self.error = name, extra, error

    def add_subcommand(self, subparsers: Any) -> None:
        parser = subparsers.add_parser(self.name, help=f"(needs the [{self.extra}] extra)")
        parser.set_defaults(func=self.run)

    def run(self, args: Any) -> int:
        fail(
            f"fleet {self.name}",
            f"needs the optional dependencies of cnmpc-fleet[{self.extra}] ({self.error}): "
            f"pip install 'cnmpc-fleet[{self.extra}]'",
        )


def _optional(module: str, name: str, extra: str) -> ModuleType | _MissingExtra:
    try:
        return importlib.import_module(module)
    except ImportError as err:
        return _MissingExtra(name, extra, err)


sim_cli = _optional("sim.cli", "sim", "sim")

SUBCOMMANDS = (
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

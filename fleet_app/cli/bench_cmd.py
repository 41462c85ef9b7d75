"""`fleet bench ...`: every benchmark of the project, each a JSON result and a table."""

from __future__ import annotations

from typing import Any

from cnmpc_fleet.cli_support.errors import OneLineParser
from fleet_app.cli.optional import optional_module

BENCH_MODULES = (
    ("fleet_operator.bench_reconcile", "reconcile", "dev"),
    ("cnmpc_node.bench_solver", "solver", "dev"),
    ("udp_proxy.bench", "proxy", "dev"),
    ("sim.bench", "sim", "sim"),
    ("local_cluster.bench_pods", "pods", "dev"),
    ("fleet_app.experiment.pod_limits", "pod-limits", "dev"),
)
"""(module providing ``add_bench(subparsers)``, bench name, extra it needs); imported by name.
A bench whose extra is missing (the container image has no MuJoCo) says so when run."""


def add_subcommand(subparsers: Any) -> None:
    """Register ``bench`` and each benchmark under it."""
    parser = subparsers.add_parser("bench", help="run a benchmark (JSON + table)")
    benches = parser.add_subparsers(dest="bench", required=True, parser_class=OneLineParser)
    for module_name, name, extra in BENCH_MODULES:
        optional_module(module_name, name, extra).add_bench(benches)

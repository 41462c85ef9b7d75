"""`fleet plan`: print the controllers, agents, resources and migrations for a fleet size."""

from __future__ import annotations

import argparse
import io
import json
import sys
from pathlib import Path
from typing import Any

import yaml

from cnmpc_fleet.cli_support.errors import fail
from cnmpc_fleet.cli_support.spec_args import add_spec_arguments, spec_from_args
from cnmpc_fleet.spec.parse import SpecError
from fleet_operator.partition import PartitionError
from fleet_operator.plan import assignment_from_json, make_plan, plan_to_json
from fleet_operator.resources import ResourceModelError


def add_subcommand(subparsers: Any) -> None:
    """Register ``plan`` on the ``fleet`` parser."""
    parser = subparsers.add_parser(
        "plan",
        help="print the CNMPC plan for a fleet (JSON contract, YAML or table)",
        description="Partition agents 1..N among CNMPCs (paper Algorithm 1, minimal "
        "migrations from --from) and size each with the resource model (Eq. 1-2).",
    )
    parser.add_argument(
        "--from",
        dest="previous",
        type=Path,
        metavar="PREVIOUS.json",
        help="an earlier `fleet plan --format json` output to migrate from",
    )
    parser.add_argument(
        "--format",
        choices=("json", "yaml", "table"),
        default="json",
        help="json (the contract, default), yaml or a table",
    )
    add_spec_arguments(parser, sections=("agents", "agentMax", "resources"))
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Compute the plan and print it; bad input exits 2 with one line on stderr."""
    try:
        spec = spec_from_args(args)
        previous = _load_previous(args.previous) if args.previous else None
        plan = plan_to_json(make_plan(spec, previous))
    except (SpecError, PartitionError, ResourceModelError) as error:
        fail("fleet plan", str(error))
    sys.stdout.write(render(plan, args.format))
    return 0


def _load_previous(path: Path) -> dict[str, list[int]]:
    try:
        document = json.loads(path.read_text())
    except OSError as error:
        raise PartitionError(f"--from {path}: cannot read: {error.strerror}") from error
    except json.JSONDecodeError as error:
        raise PartitionError(f"--from {path}: not valid JSON ({error.msg})") from error
    return assignment_from_json(document)


def render(plan: dict[str, Any], output_format: str) -> str:
    """Render the plan JSON as json, yaml or a table."""
    if output_format == "json":
        return json.dumps(plan, indent=2) + "\n"
    if output_format == "yaml":
        return yaml.safe_dump(plan, sort_keys=False)
    return _table(plan)


def _table(plan: dict[str, Any]) -> str:
    from rich.console import Console
    from rich.table import Table

    table = Table(title="CNMPC plan")
    for column in ("controller", "agents", "count", "cpu req", "cpu lim", "mem req", "mem lim"):
        table.add_column(column)
    for controller in plan["controllers"]:
        requests, limits = controller["resources"]["requests"], controller["resources"]["limits"]
        table.add_row(
            controller["name"],
            _ranges(controller["agents"]),
            str(len(controller["agents"])),
            requests["cpu"],
            limits["cpu"],
            requests["memory"],
            limits["memory"],
        )
    console = Console(width=120, record=True, file=io.StringIO())
    console.print(table)
    text = console.export_text()
    return text + f"migrations: {_migration_summary(plan['migrations'])}\n"


def _migration_summary(migrations: list[dict[str, Any]]) -> str:
    """Group moves by (from, to): ``new -> cnmpc-2: 8-10; cnmpc-1 -> cnmpc-2: 6-7``."""
    groups: dict[tuple[str, str], list[int]] = {}
    for move in migrations:
        groups.setdefault((move["from"] or "new", move["to"]), []).append(move["agent"])
    parts = [f"{src} -> {dst}: {_ranges(agents)}" for (src, dst), agents in groups.items()]
    return "; ".join(parts) or "none"


def _ranges(agents: list[int]) -> str:
    """Compress ``[1, 2, 3, 5]`` to ``1-3,5``."""
    spans: list[str] = []
    start = previous = None
    for agent in [*agents, None]:
        if agent is not None and previous is not None and agent == previous + 1:
            previous = agent
            continue
        if start is not None:
            spans.append(str(start) if start == previous else f"{start}-{previous}")
        start = previous = agent
    return ",".join(spans)

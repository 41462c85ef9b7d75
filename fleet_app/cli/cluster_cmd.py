"""`fleet cluster up|down|status|env|exec`: the local cluster of local_cluster.local."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from local_cluster import local


def _progress(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def add_subcommand(subparsers: Any) -> None:
    """Register ``cluster`` and its ``up | down | status | env | exec`` actions on ``fleet``."""
    parser = subparsers.add_parser(
        "cluster",
        help="run a local Kubernetes cluster (fake kwok nodes and one real kubelet node)",
    )
    parser.add_argument(
        "--state-dir",
        type=Path,
        default=None,
        metavar="DIR",
        help="cluster state directory (default: $CNMPC_FLEET_STATE/cluster)",
    )
    actions = parser.add_subparsers(dest="action", required=True, parser_class=type(parser))
    actions.add_parser(
        "up", help="build what is missing, start the cluster, wait until ready"
    ).set_defaults(func=run_up)
    actions.add_parser("down", help="stop every process and remove the state").set_defaults(
        func=run_down
    )
    actions.add_parser(
        "status", help="print component pids/liveness and apiserver readiness as JSON"
    ).set_defaults(func=run_status)
    actions.add_parser(
        "env", help="print `export KUBECONFIG=... PATH=...` lines for eval"
    ).set_defaults(func=run_env)
    run = actions.add_parser(
        "exec",
        help="run a command (kubectl, helm, a shell) inside the cluster's network namespace",
    )
    run.add_argument("command", nargs=argparse.REMAINDER, help="-- CMD [ARGS...]")
    run.set_defaults(func=run_exec)


def run_up(args: argparse.Namespace) -> int:
    """Start (or reuse) the cluster; print the env lines on stdout, progress on stderr."""
    try:
        local.up(args.state_dir, progress=_progress)
    except local.ClusterError as err:
        print(f"fleet cluster up: error: {err}", file=sys.stderr)
        return 1
    sys.stdout.write(local.env(args.state_dir))
    return 0


def run_down(args: argparse.Namespace) -> int:
    """Stop the cluster and remove its state."""
    local.down(args.state_dir, progress=_progress)
    return 0


def run_status(args: argparse.Namespace) -> int:
    """Print the status as JSON; exit 0 only when every component is alive and ready."""
    report = local.status(args.state_dir)
    print(json.dumps(report, indent=2, sort_keys=True))
    return 0 if report["running"] else 3


def run_env(args: argparse.Namespace) -> int:
    """Print shell lines for ``eval "$(fleet cluster env)"``."""
    try:
        sys.stdout.write(local.env(args.state_dir))
    except local.ClusterError as err:
        print(f"fleet cluster env: error: {err}", file=sys.stderr)
        return 1
    return 0


def run_exec(args: argparse.Namespace) -> int:
    """Replace this process with the command, inside the cluster's network namespace."""
    command = args.command[1:] if args.command[:1] == ["--"] else args.command
    if not command:
        print(
            "fleet cluster exec: error: give a command: fleet cluster exec -- CMD", file=sys.stderr
        )
        return 2
    try:
        local.exec_in(command, args.state_dir)
    except local.ClusterError as err:
        print(f"fleet cluster exec: error: {err}", file=sys.stderr)
        return 1
    except FileNotFoundError:
        print(f"fleet cluster exec: error: command not found: {command[0]}", file=sys.stderr)
        return 127
    return 0

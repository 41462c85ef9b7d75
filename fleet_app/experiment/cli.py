"""`fleet experiment`: the paper's experiment, robots outside over an emulated cloud link."""

from __future__ import annotations

import argparse
import logging
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

from cnmpc_fleet.cli_support.errors import fail
from cnmpc_fleet.cli_support.spec_args import add_spec_arguments, section_given, spec_from_args
from cnmpc_fleet.spec.parse import SpecError
from fleet_app.experiment.link import Direction, LinkProfile, LinkProfileError
from fleet_app.experiment.mission import ExperimentMission, MissionError

PROG = "fleet experiment"
PRIVATE_ENV = "CNMPC_FLEET_EXPERIMENT_PRIVATE"


def add_subcommand(subparsers: Any) -> None:
    """Register ``experiment`` on the ``fleet`` parser."""
    parser = subparsers.add_parser(
        "experiment",
        help="the paper's experiment: swarm in its own network namespace over an emulated "
        "cloud link, Fig. 5-8 from one run",
        description="Fly the paper's 4 -> 7 -> 10 mission (agents crossing in turns, then "
        "landing) with the MuJoCo swarm in a private network namespace whose veth to this "
        "side delays every packet (default 20 +- 10 ms each way); one CNMPC process per "
        "controller in a cgroup at Eq. 1's CPU limit; then the Fig. 5 bench (3x7 against "
        "1x21). Writes the record, Fig. 5-8 (PNG + JSON), numbers.json and "
        "experiment-summary.json; exit 1 when a check fails. Root needed; runs itself in a "
        "private network namespace when started in the host's.",
    )
    parser.add_argument(
        "--schedule",
        default="4,7,10",
        metavar="N,N,...",
        help="agents flying in each phase (default 4,7,10, the paper's)",
    )
    parser.add_argument("--with-21", action="store_true", help="append a fourth phase of 21 agents")
    parser.add_argument(
        "--phase-seconds",
        type=float,
        default=30.0,
        metavar="S",
        help="length of each phase, cut into five crossing steps (default 30)",
    )
    parser.add_argument(
        "--land-seconds",
        type=float,
        default=10.0,
        metavar="S",
        help="time given to the landing after the last phase (default 10)",
    )
    for direction in ("uplink", "downlink"):
        default = Direction()
        parser.add_argument(
            f"--{direction}-delay",
            type=float,
            default=default.delay_ms,
            metavar="MS",
            help=f"mean one-way {direction} delay added (default {default.delay_ms:g} ms)",
        )
        parser.add_argument(
            f"--{direction}-jitter",
            type=float,
            default=default.jitter_ms,
            metavar="MS",
            help=f"{direction} delay spread: uniform within +- this (default "
            f"{default.jitter_ms:g} ms)",
        )
        parser.add_argument(
            f"--{direction}-loss",
            type=float,
            default=default.loss,
            metavar="P",
            help=f"fraction of {direction} packets lost, 0..1 (default {default.loss:g})",
        )
    parser.add_argument(
        "--bench-steps",
        type=int,
        default=200,
        metavar="N",
        help="paced steps per controller of the Fig. 5 bench (0: skip it)",
    )
    parser.add_argument(
        "--ready-timeout",
        type=float,
        default=180.0,
        metavar="S",
        help="how long a new controller may take to become ready (default 180)",
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=Path("results/experiment"),
        metavar="DIR",
        help="output folder (default results/experiment)",
    )
    parser.add_argument(
        "--cluster",
        action="store_true",
        help="fly with the operator's CNMPC pods on the local cluster's real node (the chart "
        "installed with helm, the mission through the planner pod; needs `fleet image build`); "
        "default: the local scheduler's processes",
    )
    parser.add_argument(
        "--keep-cluster",
        action="store_true",
        help="with --cluster: leave a cluster this run started running (default: stop it)",
    )
    parser.add_argument(
        "--image-archive",
        type=Path,
        metavar="TAR",
        help="with --cluster: the image archive to import (default: this checkout's "
        "`fleet image build` from the image cache)",
    )
    parser.add_argument(
        "--kill-driver-at",
        type=float,
        metavar="S",
        help="at this mission time SIGKILL the controller instance driving agent 1 "
        "(needs --replicas 2: the warm instance takes over; with --cluster every process of "
        "its pod, found from the proxy pod's /metrics)",
    )
    add_spec_arguments(
        parser,
        sections=("agentMax", "replicas", "nmpc", "failsafe", "resources", "adaptive"),
    )
    parser.set_defaults(func=run)


def _private_namespace_argv() -> list[str] | None:
    """Return the command that reruns this one in a private network namespace, if needed."""
    if os.environ.get(PRIVATE_ENV):
        return None
    routes = subprocess.run(
        ["ip", "route", "show", "default"], capture_output=True, text=True, check=False
    ).stdout
    if not routes.strip():
        return None
    script = 'ip link set lo up && exec "$@"'
    command = [sys.executable, "-m", "fleet_app.cli.main", *sys.argv[1:]]
    return ["unshare", "-n", "sh", "-c", script, "sh", *command]


def _explicit_resources(args: argparse.Namespace, spec: Any) -> dict[str, Any] | None:
    """The spec's resources when a flag or --spec set them, else None (the node's defaults)."""
    if not section_given(args, "resources"):
        return None
    from cnmpc_fleet.spec.parse import spec_to_dict

    return dict(spec_to_dict(spec.resources))


def run(args: argparse.Namespace) -> int:
    """Check the settings, move into a private namespace if needed, run, print the checks."""
    try:
        schedule = tuple(int(p) for p in args.schedule.split(",") if p.strip())
        if args.with_21:
            schedule += (21,)
        mission = ExperimentMission(schedule, args.phase_seconds, args.land_seconds)
        mission.validate()
        link = LinkProfile(
            Direction(args.uplink_delay, args.uplink_jitter, args.uplink_loss),
            Direction(args.downlink_delay, args.downlink_jitter, args.downlink_loss),
        )
        link.validate()
        spec = spec_from_args(args, fixed={"agents": max(schedule)})
    except ValueError as error:
        if isinstance(error, MissionError | LinkProfileError | SpecError):
            fail(PROG, str(error))
        fail(PROG, f"--schedule: comma-separated integers, got {args.schedule!r}")
    if args.kill_driver_at is not None and spec.replicas < 2:
        fail(PROG, "--kill-driver-at needs --replicas 2 (a warm instance to take over)")
    if os.geteuid() != 0:
        fail(PROG, "needs root (network namespaces, iptables, cgroups)")
    for tool in ("ip", "nsenter", "unshare"):
        if not shutil.which(tool):
            fail(PROG, f"{tool} not found")
    rerun = _private_namespace_argv()
    if rerun is not None:
        print("fleet experiment: moving into a private network namespace", flush=True)
        return subprocess.run(rerun, env={**os.environ, PRIVATE_ENV: "1"}, check=False).returncode
    from fleet_app.experiment.run import ExperimentSettings, run_experiment

    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(name)s: %(message)s")
    settings = ExperimentSettings(
        spec, mission, link, args.out, args.bench_steps, args.ready_timeout, args.kill_driver_at
    )
    from fleet_app.demo.scheduler import SchedulerError
    from fleet_app.experiment.run import ExperimentError
    from local_cluster.local import ClusterError

    def say(line: str) -> None:
        print(line, flush=True)

    try:
        if args.cluster:
            from fleet_app.experiment.cluster_run import run_cluster_experiment

            summary = run_cluster_experiment(
                settings,
                say,
                resources=_explicit_resources(args, spec),
                keep_cluster=args.keep_cluster,
                image_archive=args.image_archive,
            )
        else:
            summary = run_experiment(settings, say)
    except (SchedulerError, ExperimentError, ClusterError, subprocess.CalledProcessError) as error:
        print(f"{PROG}: {error}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted; every process stopped, the namespace removed", file=sys.stderr)
        return 130
    numbers = summary["numbers"]
    print(f"tracking RMSE per phase: {numbers['tracking_rmse_per_phase']}")
    print(f"migrations: {numbers['migrations']}")
    print(f"delays: {numbers['delays']}")
    print(f"Fig. 5: {numbers['scheduling']}")
    print(
        f"min separation {summary['min_pairwise_distance_m']} m (rSafe {summary['r_safe']}), "
        f"failsafe events {len(summary['failsafe_events'])}, "
        f"missed cycles at migrations {summary['missed_cycles_at_migrations']}"
    )
    if summary["killed_driver"] is not None:
        print(f"killed driver: {summary['killed_driver']}")
    if summary.get("failure"):
        print(f"mission stopped early: {summary['failure']}")
    failed = [name for name, passed in summary["checks"].items() if not passed]
    print("checks: " + ("all passed" if not failed else "FAILED " + ", ".join(failed)))
    return 1 if failed else 0

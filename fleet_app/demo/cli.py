"""`fleet demo`: the closed loop on one machine (swarm, proxy, CNMPCs, scheduler, planner)."""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path
from typing import Any

from cnmpc_fleet.bench.report import machine_load, print_table
from cnmpc_fleet.cli_support.argtypes import int_list
from cnmpc_fleet.cli_support.errors import fail
from cnmpc_fleet.cli_support.spec_args import add_spec_arguments, spec_from_args
from cnmpc_fleet.spec.parse import SpecError
from fleet_app.demo.scenario import Scenario, ScenarioError

PROG = "fleet demo"


def add_subcommand(subparsers: Any) -> None:
    """Register ``demo`` on the ``fleet`` parser."""
    parser = subparsers.add_parser(
        "demo",
        help="fly the whole closed loop locally: MuJoCo swarm, proxy, CNMPCs, scheduler",
        description="Fly a growing swarm (the paper's 4 -> 7 -> 10 by default) in MuJoCo, over "
        "the UDP tunnel and the proxy, controlled by one `fleet cnmpc` process per controller "
        "that the operator's own reconcile asks for, migrating agents make-before-break when "
        "the fleet grows; the mission planner node publishes the references and the "
        "assignment. "
        "Runs in real time by default (controllers on the wall clock with their solve budget, "
        "as in a cluster: on a busy machine they fall back and the flight gets worse); "
        "--sim-time steps everything on the simulation's clock instead. "
        "Writes demo-summary.json, demo-record.npz and demo.png.",
    )
    parser.add_argument(
        "--schedule",
        type=int_list(0, 100_000, distinct=False),
        default=[4, 7, 10],
        metavar="N,N,...",
        help="agents flying in each phase (default 4,7,10)",
    )
    parser.add_argument(
        "--phase-seconds", type=float, default=20.0, metavar="S", help="length of each phase"
    )
    parser.add_argument(
        "--out", type=Path, default=Path("results/demo"), metavar="DIR", help="output folder"
    )
    parser.add_argument(
        "--ready-timeout",
        type=float,
        default=120.0,
        metavar="S",
        help="how long a new controller may take to become ready",
    )
    parser.add_argument(
        "--sim-time",
        action="store_true",
        help="the stepped clock: the physics wait at every control tick for every agent's "
        "command, the controllers take their time from the odometry and solve to convergence "
        "(no wall-clock budget), so a slow machine flies the same mission slower, not worse "
        "(default: real time)",
    )
    add_spec_arguments(parser, sections=("agentMax", "nmpc", "failsafe"))
    parser.set_defaults(func=run)


def scenario_from_args(args: argparse.Namespace) -> Scenario:
    """Build and check the scenario; raise ScenarioError naming the bad flag."""
    scenario = Scenario(schedule=tuple(args.schedule), phase_seconds=args.phase_seconds)
    scenario.validate()
    return scenario


def run(args: argparse.Namespace) -> int:
    """Fly the mission and print what happened."""
    from fleet_app.demo.run import DemoSettings, run_demo
    from fleet_app.demo.scheduler import SchedulerError

    try:
        scenario = scenario_from_args(args)
        spec = spec_from_args(args, fixed={"agents": max(scenario.schedule)})
    except (ScenarioError, SpecError) as error:
        fail(PROG, str(error))
    if args.sim_time:
        check_stepped_clock(spec.nmpc.sampling_time)
    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(name)s: %(message)s")
    settings = DemoSettings(spec, scenario, args.out, args.ready_timeout, args.sim_time)
    hint = None if args.sim_time else busy_hint(machine_load())
    if hint:
        print(hint, flush=True)
    try:
        summary = run_demo(settings, lambda line: print(line, flush=True))
    except SchedulerError as error:
        print(f"{PROG}: {error}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted; every controller process was stopped", file=sys.stderr)
        return 130
    print_table(
        f"fleet demo: schedule {list(scenario.schedule)}, agentMax {spec.agent_max}, "
        f"min separation {summary['min_pairwise_distance']:.2f} m (rSafe {spec.nmpc.r_safe})",
        ("phase", "agents", "controllers", "handover s", "worst error m"),
        [
            [
                phase["phase"],
                phase["agents"],
                " ".join(
                    f"{name}@g{c['generation']}:{c['agents']}"
                    for name, c in handover["controllers"].items()
                ),
                handover["seconds"],
                phase["worst_error_m"],
            ]
            for phase, handover in zip(summary["phases"], summary["handovers"], strict=False)
        ],
    )
    print(f"failsafe events: {len(summary['failsafe_events'])}")
    lockstep = summary["lockstep"]
    if lockstep["clock"] == "sim":
        print(
            f"stepped clock: the physics waited for the controllers {lockstep['waits']} time(s), "
            f"{lockstep['wall_seconds']:.1f} s of wall time in all"
            + (f", {lockstep['timeouts']} timed out" if lockstep["timeouts"] else "")
        )
    elif lockstep["waits"]:
        print(
            f"the simulation waited {lockstep['waits']} time(s), {lockstep['wall_seconds']:.1f} s "
            "in all, for controllers that fell behind real time (a busy machine)"
        )
    print(f"summary: {summary['files']['summary']}, plot: {summary['files']['plot']}")
    failed = [name for name, passed in summary["checks"].items() if not passed]
    print("checks: " + ("all passed" if not failed else "FAILED " + ", ".join(failed)))
    if failed and hint:
        print(hint)
    return 1 if failed else 0


def check_stepped_clock(sampling_time: float) -> None:
    """Exit 2 with one line unless the controllers' period fits the simulation's stepped
    clock (a whole number of odometry periods)."""
    from sim.runner import SimConfig, SimConfigError

    config = SimConfig(cloud_period=sampling_time)
    try:
        config.validate()
    except SimConfigError:
        fail(
            PROG,
            f"--sim-time needs --nmpc-sampling-time to be a multiple of the simulation's "
            f"odometry period ({1.0 / config.odometry_rate:g} s), got {sampling_time:g}",
        )


def busy_hint(load: dict[str, float]) -> str | None:
    """Say so when other work already loads the machine before the demo starts.

    The demo runs in real time by default: on a busy machine controllers miss their
    deadlines and fall back, which is the machine's fault, not the code's (``--sim-time``
    does not depend on the machine's speed).
    """
    if load["load_1min"] <= 0.5 * load["cores"]:
        return None
    return (
        f"note: the machine is busy (load average {load['load_1min']:.1f} on "
        f"{load['cores']:.0f} cores before the demo started): controllers may miss their "
        "deadlines and fall back; re-run when it is quiet, or with --sim-time"
    )

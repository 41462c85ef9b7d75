"""`fleet planner`: the mission planner node for one Fleet."""

from __future__ import annotations

import argparse
import logging
import signal
from typing import Any

from cnmpc_fleet.cli.errors import fail

PROG = "fleet planner"


def add_subcommand(subparsers: Any) -> None:
    """Register ``planner`` on the ``fleet`` parser."""
    parser = subparsers.add_parser(
        "planner",
        help="the mission planner node: take-off, land and agent count over ROS 2",
        description="Take /fleet/mission/desired_agents and /fleet/mission/command (takeoff, "
        "land); patch the Fleet's spec.agents; republish the operator's assignment on "
        "/fleet/assignment; publish every agent's /uav<i>/reference. Uses KUBECONFIG or the "
        "in-cluster config.",
    )
    parser.add_argument("--fleet", required=True, metavar="NAME", help="the Fleet to plan for")
    parser.add_argument("--namespace", default="default", metavar="NS")
    parser.add_argument("--altitude", type=float, default=1.0, metavar="M", help="hover height")
    parser.add_argument("--rate", type=float, default=2.0, metavar="HZ", help="loop rate")
    parser.add_argument(
        "--cross-every",
        type=float,
        default=0.0,
        metavar="S",
        help="airborne, neighbours in a row swap places every S seconds, rows taking turns "
        "(mission_planner/formation.py Crossing); 0 = hover at the take-off points",
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Plan until SIGTERM."""
    if not 0.2 <= args.altitude <= 100:
        fail(PROG, f"--altitude: must be 0.2..100 m, got {args.altitude}")
    if not 0.1 <= args.rate <= 50:
        fail(PROG, f"--rate: must be 0.1..50 Hz, got {args.rate}")
    if args.cross_every and not 2 <= args.cross_every <= 3600:
        fail(PROG, f"--cross-every: must be 0 or 2..3600 s, got {args.cross_every}")
    from kubernetes import config

    from cnmpc_fleet.ros.transport import open_transport
    from mission_planner.formation import Crossing
    from mission_planner.kube import FleetClient
    from mission_planner.mission import Mission
    from mission_planner.node import PlannerNode

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    try:
        config.load_incluster_config()  # type: ignore[no-untyped-call]
    except config.ConfigException:
        config.load_kube_config()  # type: ignore[no-untyped-call]
    with open_transport("mission_planner") as transport:
        node = PlannerNode(
            transport,
            FleetClient(args.namespace, args.fleet),
            Mission(
                altitude=args.altitude,
                crossing=Crossing(args.cross_every) if args.cross_every else None,
            ),
            rate=args.rate,
        )
        signal.signal(signal.SIGTERM, lambda *_: node.stop())
        try:
            node.run()
        except KeyboardInterrupt:
            pass
        finally:
            node.close()
    return 0

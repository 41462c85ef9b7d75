"""`fleet planner`: the mission planner node for one Fleet."""

from __future__ import annotations

import argparse
import logging
import signal
import time
from typing import TYPE_CHECKING, Any

from cnmpc_fleet.cli_support.argtypes import bounded_float, endpoint
from cnmpc_fleet.cli_support.errors import fail
from cnmpc_fleet.cli_support.kubeconfig import load_or_fail

if TYPE_CHECKING:
    from cnmpc_fleet.http.probes import ProbeServer
    from mission_planner.node import PlannerNode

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
    parser.add_argument(
        "--namespace", default="default", metavar="NS", help="the Fleet's namespace (default)"
    )
    parser.add_argument(
        "--altitude",
        type=bounded_float(0.2, 100.0),
        default=1.0,
        metavar="M",
        help="hover height, 0.2..100 m",
    )
    parser.add_argument(
        "--rate",
        type=bounded_float(0.1, 50.0),
        default=2.0,
        metavar="HZ",
        help="loop rate, 0.1..50 Hz (default 2)",
    )
    parser.add_argument(
        "--http",
        type=endpoint,
        default=None,
        metavar="HOST:PORT",
        help="serve /healthz and Prometheus /metrics here (e.g. 0.0.0.0:8080 in a pod)",
    )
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
    if args.cross_every and not 2 <= args.cross_every <= 3600:
        fail(PROG, f"--cross-every: must be 0 or 2..3600 s, got {args.cross_every}")
    from cnmpc_fleet.ros.transport import open_transport
    from mission_planner.formation import Crossing
    from mission_planner.kube import FleetClient
    from mission_planner.mission import Mission
    from mission_planner.node import PlannerNode

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    load_or_fail(PROG)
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
        probes = None if args.http is None else _serve(node, *args.http)
        signal.signal(signal.SIGTERM, lambda *_: node.stop())
        try:
            node.run()
        except KeyboardInterrupt:
            pass
        finally:
            if probes is not None:
                probes.close()
            node.close()
    return 0


def _serve(node: PlannerNode, host: str, port: int) -> ProbeServer:
    """Serve the planner's probes: healthy while the loop stepped within ten periods."""
    from cnmpc_fleet.http.probes import ProbeServer
    from mission_planner.metrics import render

    def healthy() -> bool:
        return node.last_step > 0 and time.monotonic() - node.last_step < 10.0 / node.rate + 1.0

    return ProbeServer(
        host, port, healthy=healthy, ready=healthy, metrics=lambda: render(node)
    ).start()

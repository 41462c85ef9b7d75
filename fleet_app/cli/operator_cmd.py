"""`fleet operator`: run the kopf operator that reconciles Fleets into CNMPC Deployments."""

from __future__ import annotations

import argparse
import logging
from typing import Any

from cnmpc_fleet.cli_support.argtypes import endpoint
from cnmpc_fleet.cli_support.kubeconfig import load_or_fail


def add_subcommand(subparsers: Any) -> None:
    """Register ``operator`` on the ``fleet`` parser."""
    parser = subparsers.add_parser(
        "operator",
        help="run the Fleet operator (kopf) against the current kubeconfig",
        description="Watch Fleet resources and keep one CNMPC Deployment and Service per "
        "controller, sized by the resource model. Uses KUBECONFIG or the in-cluster config.",
    )
    parser.add_argument(
        "--namespace",
        action="append",
        default=[],
        metavar="NS",
        help="watch only this namespace (repeatable); default: all namespaces",
    )
    parser.add_argument(
        "--health",
        metavar="HOST:PORT",
        default=None,
        help="serve kopf's liveness probe at http://HOST:PORT/healthz",
    )
    parser.add_argument(
        "--adaptive",
        action="store_true",
        help="subscribe to /fleet/controller_status (ROS 2) and adapt CPU for Fleets with "
        "spec.adaptive.enabled (operator/fleet_operator/adaptive.py)",
    )
    parser.add_argument(
        "--metrics",
        type=endpoint,
        metavar="HOST:PORT",
        default=None,
        help="serve Prometheus /metrics (reconciles, failures, objects applied, events) at "
        "http://HOST:PORT/metrics",
    )
    parser.add_argument("--verbose", action="store_true", help="debug logging")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Start kopf with the operator's handlers; returns when the operator stops."""
    load_or_fail("fleet operator")
    import kopf

    from fleet_operator import handlers  # importing registers the handlers with kopf

    kopf.configure(verbose=args.verbose)
    logging.getLogger("fleet_operator").setLevel(logging.INFO)
    if not args.verbose:
        logging.getLogger("kopf.objects").setLevel(logging.WARNING)
    handlers.WATCHED_NAMESPACES[:] = args.namespace
    handlers.ADAPTIVE = args.adaptive
    liveness = f"http://{args.health}/healthz" if args.health else None
    probes = None
    if args.metrics is not None:
        from cnmpc_fleet.http.probes import ProbeServer

        metrics = handlers.reconciler().metrics
        probes = ProbeServer(
            *args.metrics, healthy=lambda: True, ready=lambda: True, metrics=metrics.render
        ).start()
    try:
        kopf.run(
            standalone=True,
            clusterwide=not args.namespace,
            namespaces=args.namespace,
            liveness_endpoint=liveness,
        )
    finally:
        if probes is not None:
            probes.close()
    return 0

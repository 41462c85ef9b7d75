"""`fleet operator`: run the kopf operator that reconciles Fleets into CNMPC Deployments."""

from __future__ import annotations

import argparse
import logging
from typing import Any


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
    parser.add_argument("--verbose", action="store_true", help="debug logging")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Start kopf with the operator's handlers; returns when the operator stops."""
    import kopf
    from kubernetes import config

    from fleet_operator import handlers  # importing registers the handlers with kopf

    try:
        config.load_incluster_config()
    except config.ConfigException:
        config.load_kube_config()
    kopf.configure(verbose=args.verbose)
    logging.getLogger("fleet_operator").setLevel(logging.INFO)
    if not args.verbose:
        logging.getLogger("kopf.objects").setLevel(logging.WARNING)
    handlers.WATCHED_NAMESPACES[:] = args.namespace
    handlers.ADAPTIVE = args.adaptive
    liveness = f"http://{args.health}/healthz" if args.health else None
    kopf.run(
        standalone=True,
        clusterwide=not args.namespace,
        namespaces=args.namespace,
        liveness_endpoint=liveness,
    )
    return 0

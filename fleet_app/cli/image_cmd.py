"""`fleet image build`: the project's image built without Docker, imported into the local node."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from cnmpc_fleet.spec.model import FleetSpec
from local_cluster import image, local


def _progress(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def add_subcommand(subparsers: Any) -> None:
    """Register ``image build`` on ``fleet``."""
    parser = subparsers.add_parser(
        "image", help="build the container image without Docker (buildah, debootstrap base)"
    )
    actions = parser.add_subparsers(dest="action", required=True, parser_class=type(parser))
    build = actions.add_parser(
        "build",
        help="build the Dockerfile (cached by a hash of its inputs) and import it into the "
        "running local cluster's node",
    )
    build.add_argument("--context", type=Path, default=image.REPO_ROOT, help="build context")
    build.add_argument(
        "--image", default=FleetSpec().image, help="image name (default: the Fleet's default)"
    )
    build.add_argument("--extras", default="", help="pyproject extras to add, e.g. sim,plots")
    build.add_argument(
        "--no-import",
        action="store_true",
        help="only build the archive; do not import it into the local cluster",
    )
    build.add_argument(
        "--state-dir", type=Path, default=None, help="local cluster state dir to import into"
    )
    build.set_defaults(func=run_build)


def run_build(args: argparse.Namespace) -> int:
    """Build (or find cached) and import; print the archive path on stdout."""
    try:
        built = image.build(args.context, image=args.image, extras=args.extras, progress=_progress)
        if not args.no_import:
            marker = image.marker_reference(built.reference, built.key)
            imported = local.ensure_image(built.archive, built.reference, marker, args.state_dir)
            _progress(
                f"[image] {built.reference}: "
                + ("imported into the local cluster's node" if imported else "already on the node")
                if imported is not None
                else "[image] no local cluster running: not imported (it is on `fleet cluster up`"
                " when a test or `fleet image build` asks for it)"
            )
    except (image.ImageError, local.ClusterError) as err:
        print(f"fleet image build: error: {err}", file=sys.stderr)
        return 1
    print(built.archive)
    return 0

"""`fleet crd`: print (or write) the Fleet CRD generated from the spec model."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from cnmpc_fleet.cli_support.errors import fail
from cnmpc_fleet.spec.chart import chart_files
from cnmpc_fleet.spec.crd import render_crd


def add_subcommand(subparsers: Any) -> None:
    """Register ``crd`` on the ``fleet`` parser."""
    parser = subparsers.add_parser("crd", help="print the Fleet CRD generated from the spec model")
    parser.add_argument("--write", type=Path, metavar="FILE", help="write it to FILE instead")
    parser.add_argument(
        "--chart",
        type=Path,
        metavar="DIR",
        help="also write the Helm chart's generated files (crds/, values.yaml, "
        "values.schema.json) into DIR",
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Print or write the CRD."""
    text = render_crd()
    if args.chart:
        for relative, content in chart_files().items():
            _write(args.chart / relative, content, "--chart", make_parent=True)
    if args.write:
        _write(args.write, text, "--write")
    else:
        sys.stdout.write(text)
    return 0


def _write(path: Path, text: str, flag: str, make_parent: bool = False) -> None:
    """Write ``text`` to ``path``; a path that cannot be written is one line and exit 2."""
    try:
        if make_parent:
            path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    except OSError as error:
        fail("fleet crd", f"{flag} {path}: cannot write: {error.strerror or error}")

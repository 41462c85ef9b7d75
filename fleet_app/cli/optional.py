"""Subcommands whose optional dependencies may be missing (the container image has no MuJoCo).

A subcommand module that cannot be imported for want of an extra registers a stand-in that
fails with one line naming the extra, instead of the whole `fleet` CLI failing to start.
"""

from __future__ import annotations

import importlib
from types import ModuleType
from typing import Any

from cnmpc_fleet.cli_support.errors import fail


class MissingExtra:
    """Registers ``name`` on a subparsers object; running it names the extra to install."""

    def __init__(self, name: str, extra: str, error: ImportError) -> None:
        self.name, self.extra, self.error = name, extra, error

    def register(self, subparsers: Any) -> None:
        parser = subparsers.add_parser(self.name, help=f"(needs the [{self.extra}] extra)")
        parser.set_defaults(func=self.run)

    add_subcommand = register
    add_bench = register

    def run(self, args: Any) -> int:
        fail(
            f"fleet {self.name}",
            f"needs the optional dependencies of cnmpc-fleet[{self.extra}] ({self.error}): "
            f"pip install 'cnmpc-fleet[{self.extra}]'",
        )


def optional_module(module: str, name: str, extra: str) -> ModuleType | MissingExtra:
    """Import ``module``, or return the stand-in for subcommand ``name`` of extra ``extra``."""
    try:
        return importlib.import_module(module)
    except ImportError as err:
        return MissingExtra(name, extra, err)

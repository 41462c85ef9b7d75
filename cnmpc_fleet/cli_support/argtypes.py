"""Argument types every `fleet` subcommand shares, so bad input is one line and exit 2.

argparse turns an ``ArgumentTypeError`` into ``prog: error: argument --x: <message>``, which
:class:`cnmpc_fleet.cli_support.errors.OneLineParser` prints as one line with exit code 2.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence


def int_list(
    low: int = 1, high: int = 100_000, *, distinct: bool = True
) -> Callable[[str], list[int]]:
    """Return a type for ``1,2,4``: integers in ``low..high`` (distinct unless told otherwise),
    kept in the order given."""

    def parse(text: str) -> list[int]:
        try:
            values = [int(part) for part in text.split(",") if part.strip()]
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"must be comma-separated integers, got {text!r}"
            ) from None
        if not values:
            raise argparse.ArgumentTypeError("must name at least one integer")
        if any(not low <= value <= high for value in values):
            raise argparse.ArgumentTypeError(f"every value must be {low}..{high}, got {text!r}")
        if distinct and len(set(values)) != len(values):
            raise argparse.ArgumentTypeError(f"values must be distinct, got {text!r}")
        return values

    return parse


def bounded_int(low: int, high: int) -> Callable[[str], int]:
    """Return a type for one integer in ``low..high``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"must be {low}..{high}, got {text!r}")
        return value

    return parse


def bounded_float(low: float, high: float, *, low_open: bool = False) -> Callable[[str], float]:
    """Return a type for a finite number in ``[low, high]`` (``(low, high]`` if ``low_open``)."""
    opening = "(" if low_open else "["

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
        above_low = value > low if low_open else value >= low
        if not (above_low and value <= high):
            raise argparse.ArgumentTypeError(
                f"must be in {opening}{low:g}, {high:g}], got {text!r}"
            )
        return value

    return parse


def choice_list(choices: Sequence[str]) -> Callable[[str], list[str]]:
    """Return a type for a comma-separated, non-empty subset of ``choices``."""

    def parse(text: str) -> list[str]:
        names = [part.strip() for part in text.split(",") if part.strip()]
        unknown = [name for name in names if name not in choices]
        if unknown or not names:
            raise argparse.ArgumentTypeError(
                f"must be a comma-separated subset of {','.join(choices)}, got {text!r}"
            )
        return names

    return parse


def endpoint(text: str) -> tuple[str, int]:
    """Parse ``HOST:PORT`` (port 0..65535; 0 lets the kernel pick) into ``(host, port)``."""
    host, _, port = text.rpartition(":")
    if not host or not port.isdigit() or int(port) > 65535:
        raise argparse.ArgumentTypeError(f"must be HOST:PORT, got {text!r}")
    return host, int(port)

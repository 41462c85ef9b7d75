"""Summaries (median, p95, max) and how every `fleet bench` reports them: JSON + table."""

from __future__ import annotations

import json
import math
import os
import platform
import statistics
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any


def machine_load() -> dict[str, float]:
    """Return the 1-minute load average and the core count: numbers taken on a busy
    machine are inflated, and the report says so."""
    return {"load_1min": os.getloadavg()[0], "cores": float(os.cpu_count() or 1)}


def machine_was_busy(machine: dict[str, dict[str, float]]) -> bool:
    """Tell whether other work loaded the machine: the load after the run counts the
    benchmark's own core, the load before does not."""
    before, after = machine["before"], machine["after"]
    others = max(before["load_1min"], after["load_1min"] - 1.0)
    return others > 0.5 * before["cores"]


BUSY_HINT = (
    "the machine was busy (load average above half the cores): times are inflated; "
    "re-run when it is quiet"
)
"""What a benchmark or the demo prints when :func:`machine_was_busy`."""


def percentile(values: Sequence[float], fraction: float) -> float:
    """Return the nearest-rank percentile (``fraction`` in [0, 1]) of ``values``."""
    if not values:
        return math.nan
    ordered = sorted(values)
    rank = max(1, math.ceil(fraction * len(ordered)))
    return ordered[rank - 1]


def summary(values: Sequence[float]) -> dict[str, float]:
    """Return count, median, p95, p99 and max of a sample."""
    if not values:
        return {"count": 0, "median": math.nan, "p95": math.nan, "p99": math.nan, "max": math.nan}
    return {
        "count": len(values),
        "median": statistics.median(values),
        "p95": percentile(values, 0.95),
        "p99": percentile(values, 0.99),
        "max": max(values),
    }


def environment() -> dict[str, Any]:
    """Describe the machine a result was measured on."""
    import os

    return {
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "cpus": os.cpu_count(),
        "time": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }


def write_json(result: dict[str, Any], out_dir: Path, name: str) -> Path:
    """Write ``result`` to ``out_dir/name.json`` and return the path."""
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"{name}.json"
    path.write_text(json.dumps({"environment": environment(), **result}, indent=2) + "\n")
    return path


def print_table(title: str, columns: Sequence[str], rows: Sequence[Sequence[Any]]) -> None:
    """Print a table with rich."""
    from rich.console import Console
    from rich.table import Table

    table = Table(title=title)
    for column in columns:
        table.add_column(column)
    for row in rows:
        table.add_row(*(fmt(cell) for cell in row))
    Console().print(table)


def fmt(value: Any) -> str:
    """Format a table cell: floats with three significant decimals."""
    if isinstance(value, float):
        return "nan" if math.isnan(value) else f"{value:.3f}"
    return str(value)

"""Busy loops that load the CPU on purpose: the benches' host load and the tests' overloaded pod."""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

LOOP = (
    "import os, sys\nos.setpriority(os.PRIO_PROCESS, 0, int(sys.argv[1]))\nwhile True:\n    pass\n"
)
"""A busy loop at the nice level given: its weight beside other processes is set by that
nice, whatever nice its starter runs at."""


@contextmanager
def busy_loops(
    count: int, nice: int | None = None, cgroup: Path | None = None
) -> Iterator[list[int]]:
    """``count`` busy loops while the block runs; yields their pids; killed and reaped on exit.

    ``nice`` defaults to this process's. With ``cgroup`` (a cgroup v1 directory) they are moved
    into it, so they share its CPU weight and quota with the processes already there."""
    level = os.getpriority(os.PRIO_PROCESS, 0) if nice is None else nice
    loops = [
        subprocess.Popen([sys.executable, "-c", LOOP, str(level)], stdin=subprocess.DEVNULL)
        for _ in range(count)
    ]
    try:
        if cgroup is not None:
            for loop in loops:
                (cgroup / "cgroup.procs").write_text(str(loop.pid))
        yield [loop.pid for loop in loops]
    finally:
        for loop in loops:
            loop.kill()
            loop.wait(timeout=30)

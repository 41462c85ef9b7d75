"""The benches' and tests' busy loops: running at the nice asked for, gone after the block."""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from pathlib import Path

from local_cluster.busy_loops import busy_loops


def _nice_of(pid: int) -> int:
    return int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[16])


def _eventually(probe: Callable[[], bool], timeout: float = 60.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if probe():
            return True
        time.sleep(0.05)
    return False


def test_busy_loops_run_at_the_nice_asked_for_and_are_gone_after() -> None:
    wanted = min(os.getpriority(os.PRIO_PROCESS, 0) + 1, 19)
    with busy_loops(2, nice=wanted) as pids:
        assert len(set(pids)) == 2
        assert _eventually(lambda: all(_nice_of(pid) == wanted for pid in pids))
    assert not any(Path(f"/proc/{pid}").exists() for pid in pids)

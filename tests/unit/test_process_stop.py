"""Stopping a component's process: `down` returns only once the process has finished exiting."""

from __future__ import annotations

import subprocess
import sys

from local_cluster import local


def test_a_stopped_process_is_gone_when_stop_returns() -> None:
    child = subprocess.Popen(
        [sys.executable, "-c", "import time; time.sleep(60)"], start_new_session=True
    )
    local._stop_process(child.pid, sys.executable)
    assert local._proc_state(child.pid) is None, "reaped, not running or a zombie"


def test_a_process_stopped_right_after_its_start_is_gone() -> None:
    """Popen returns at the exec, before the loader has set the new command line up: the CI
    run of f711611 found such a child (state D, no cmdline yet) taken for someone else's."""
    for _ in range(20):
        child = subprocess.Popen([sys.executable, "-c", "pass"], start_new_session=True)
        local._stop_process(child.pid, sys.executable)
        assert local._proc_state(child.pid) is None


def test_a_process_running_the_binary_is_recognised_by_its_executable() -> None:
    child = subprocess.Popen(
        [sys.executable, "-c", "import time; time.sleep(60)"], start_new_session=True
    )
    try:
        assert local._runs_executable(child.pid, sys.executable)
        assert not local._runs_executable(child.pid, "/bin/sh")
    finally:
        local._stop_process(child.pid, sys.executable)


def test_a_process_that_ignores_sigterm_is_killed_and_gone() -> None:
    ignore = "import signal, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); time.sleep(60)"
    child = subprocess.Popen([sys.executable, "-c", ignore], start_new_session=True)
    previous, local.STOP_GRACE_SECONDS = local.STOP_GRACE_SECONDS, 0.5
    try:
        local._stop_process(child.pid, sys.executable)
    finally:
        local.STOP_GRACE_SECONDS = previous
    assert local._proc_state(child.pid) is None

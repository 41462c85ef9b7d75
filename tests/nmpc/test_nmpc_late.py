"""Safe when late: a CPU hog on the controller's core makes solves miss their deadline, and
commands act only when their solve has ended; no pair comes closer than rSafe (checked at
the plant's 100 Hz). A test of safety, not of speed: nothing here asserts a time."""

from __future__ import annotations

import dataclasses
import os
import shutil
import subprocess
import sys
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from cnmpc_fleet.spec.model import NmpcSpec
from cnmpc_node.closed_loop import circle_swap, simulate
from cnmpc_node.scenario_file import stacked_swap

RUSHED = dataclasses.replace(NmpcSpec(), time_budget=0.02)
"""A budget tight enough that the hog makes solves miss it on any machine seen so far."""

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(shutil.which("taskset") is None, reason="needs taskset (util-linux)"),
]


@pytest.fixture
def hogged_core() -> Iterator[int]:
    """Pin this process to one core and run a busy loop pinned to the same core."""
    before = os.sched_getaffinity(0)
    core = min(before)
    os.sched_setaffinity(0, {core})
    hog = subprocess.Popen(
        ["taskset", "-c", str(core), sys.executable, "-c", "while True: pass"],
        stdin=subprocess.DEVNULL,
    )
    try:
        yield core
    finally:
        hog.kill()
        hog.wait(timeout=10)
        os.sched_setaffinity(0, before)


@pytest.mark.parametrize("scenario", [circle_swap(7), stacked_swap(6)], ids=lambda s: s.name)
def test_a_hog_on_the_controllers_core_never_brings_a_pair_below_rsafe(
    hogged_core: int, scenario: Any
) -> None:
    result = simulate(RUSHED, scenario, steps=60, late_commands=True, reach_tolerance=0.2)
    assert result.min_separation >= RUSHED.r_safe, result.min_separation
    assert all(np.all(np.isfinite(p)) for p in result.positions)

"""Safe when late (late-safe mode, as `fleet cnmpc` runs): solves that miss their tick, for
one period or for seconds, never bring a pair below rSafe (checked at the plant's 100 Hz).

The stalls are injected (a solve that ends that much later) or real (a CPU hog pinned to the
controller's core with taskset). Tests of safety, not of speed: nothing here asserts a time.
"""

from __future__ import annotations

import dataclasses
import os
import shutil
import subprocess
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from cnmpc_fleet.spec.model import NmpcSpec
from cnmpc_node.closed_loop import circle_swap, simulate
from cnmpc_node.scenario_file import load, stacked_swap

SPEC = NmpcSpec()
RUSHED = dataclasses.replace(SPEC, time_budget=0.02)
"""A budget tight enough that the hog makes solves miss it on any machine seen so far."""
SCENARIOS = Path(__file__).resolve().parents[2] / "cnmpc_node" / "scenarios"

pytestmark = pytest.mark.slow

STALLS: dict[str, Callable[[int], float]] = {
    "150ms-every-4th": lambda k: 0.15 if k % 4 == 3 else 0.0,
    "1s-every-5th": lambda k: 1.0 if k % 5 == 4 else 0.0,
    "5s-once": lambda k: 5.0 if k == 8 else 0.0,
}


@pytest.mark.parametrize("stall", STALLS, ids=str)
@pytest.mark.parametrize("scenario", [circle_swap(7), stacked_swap(6)], ids=lambda s: s.name)
def test_solves_stalled_past_their_tick_for_any_length_keep_every_pair_apart(
    scenario: Any, stall: str
) -> None:
    result = simulate(SPEC, scenario, steps=80, late_safe=True, stall=STALLS[stall])
    assert result.late_ticks > 0, "the stall made answers miss their tick"
    assert result.min_separation >= SPEC.r_safe, result.min_separation
    assert all(np.all(np.isfinite(p)) for p in result.positions)


def test_a_controller_that_misses_every_other_tick_still_brings_its_agents_home() -> None:
    """Safe when late must not mean stuck when late: the answers that do come are flown."""
    result = simulate(
        SPEC,
        circle_swap(7),
        steps=120,
        late_safe=True,
        stall=STALLS["150ms-every-4th"],
        reach_tolerance=0.2,
    )
    assert result.late_ticks > 0
    assert result.reach_time is not None, result.final_error


@pytest.fixture
def hogged_core() -> Iterator[int]:
    """Pin this process to one core and run a busy loop pinned to the same core."""
    if shutil.which("taskset") is None:
        pytest.skip("needs taskset (util-linux)")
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


@pytest.mark.parametrize(
    "scenario",
    [circle_swap(7), stacked_swap(6), load(SCENARIOS / "dense-grid-10.yaml", SPEC.r_safe).scenario],
    ids=lambda s: s.name,
)
def test_a_hog_on_the_controllers_core_never_brings_a_pair_below_rsafe(
    hogged_core: int, scenario: Any
) -> None:
    result = simulate(RUSHED, scenario, steps=60, late_safe=True, reach_tolerance=0.2)
    assert result.min_separation >= RUSHED.r_safe, result.min_separation
    assert all(np.all(np.isfinite(p)) for p in result.positions)

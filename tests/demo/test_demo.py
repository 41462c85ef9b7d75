"""`fleet demo` end to end: real MuJoCo, UDP, proxy, DDS and `fleet cnmpc` processes.

A small mission that still does everything the default one does: take off, a head-on swap
(collision avoidance), a phase where the fleet grows past agentMax so one agent migrates to a
new controller while flying, and the swap back during that handover.

It runs on the stepped clock (``sim_time``): the physics wait for every control tick's
commands and the controllers solve to convergence on the odometry's clock, so what it
asserts about the flight does not depend on the machine's speed or load.
"""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import pytest

from cnmpc_fleet.spec.model import FleetSpec
from fleet_app.demo.run import DemoSettings, run_demo
from fleet_app.demo.scenario import Scenario

pytestmark = [pytest.mark.slow, pytest.mark.dds]
READY_TIMEOUT = 600.0
"""Wall seconds a controller process may take to start (imports, solver build, warm-up,
first solve): behaviour, not speed, so generous enough for a machine as loaded as it gets."""


@pytest.mark.timeout(3 * 900)  # three controller start-ups and the flight, on the stepped clock
def test_the_fleet_grows_past_agent_max_and_the_migrating_agent_never_drops(
    tmp_path: Path,
) -> None:
    spec = dataclasses.replace(FleetSpec(agents=4), agent_max=3)
    scenario = Scenario(schedule=(3, 4), phase_seconds=10.0)
    settings = DemoSettings(spec, scenario, tmp_path, ready_timeout=READY_TIMEOUT, sim_time=True)
    summary = run_demo(settings, print)

    first, second = summary["handovers"]
    assert first["controllers"] == {"cnmpc-1": {"agents": [1, 2, 3], "generation": 1}}
    assert second["controllers"] == {
        "cnmpc-1": {"agents": [1, 2], "generation": 2},
        "cnmpc-2": {"agents": [3, 4], "generation": 2},
    }
    assert {"agent": 3, "source": "cnmpc-1", "target": "cnmpc-2"} in second["migrations"]
    assert summary["proxy"]["active"] == {
        "1": ["cnmpc-1", 2],
        "2": ["cnmpc-1", 2],
        "3": ["cnmpc-2", 2],
        "4": ["cnmpc-2", 2],
    }
    assert summary["failsafe_events"] == [], "no agent ever went without commands"
    for phase in summary["phases"]:
        assert phase["worst_error_m"] < 0.15, phase
    assert spec.nmpc.r_safe <= summary["min_pairwise_distance"] < 1.4, "the swap came close"
    assert {(c["controller"], c["generation"]) for c in summary["controllers"]} == {
        ("cnmpc-1", 1),
        ("cnmpc-1", 2),
        ("cnmpc-2", 2),
    }
    assert summary["checks"] == {
        "every_phase_flown": True,
        "every_agent_arrived": True,
        "separation_kept": True,
        "no_failsafe": True,
    }
    assert summary["lockstep"]["clock"] == "sim" and summary["lockstep"]["timeouts"] == 0
    for name in ("demo-summary.json", "demo-record.npz", "demo.png"):
        assert (tmp_path / name).stat().st_size > 0
    assert sorted(p.name for p in (tmp_path / "logs").iterdir()) == [
        "cnmpc-1-g1.log",
        "cnmpc-1-g2.log",
        "cnmpc-2-g2.log",
    ]


def test_a_bad_schedule_exits_with_one_line_naming_the_flag() -> None:
    done = subprocess.run(
        [sys.executable, "-m", "fleet_app.cli.main", "demo", "--schedule", "4,x"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 2
    assert done.stderr.strip().splitlines() == [
        "fleet demo: error: argument --schedule: must be comma-separated integers, got '4,x'"
    ]


def test_a_sampling_time_off_the_stepped_clock_exits_with_one_line() -> None:
    argv = ["demo", "--sim-time", "--nmpc-sampling-time", "0.11"]
    done = subprocess.run(
        [sys.executable, "-m", "fleet_app.cli.main", *argv],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 2
    assert done.stderr.strip().splitlines() == [
        "fleet demo: error: --sim-time needs --nmpc-sampling-time to be a multiple of the "
        "simulation's odometry period (0.02 s), got 0.11"
    ]

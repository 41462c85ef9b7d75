"""A shortened `fleet experiment` (2 -> 4 agents): every part for real, in private namespaces.

The swarm flies in its own network namespace over the emulated link to the proxy, the
controllers run in cgroups at Eq. 1's limits, the Fig. 5 bench runs briefly, the figures and
the summary are written, and nothing is left behind. Whether the flight passes its checks
depends on how busy the machine is (real time on a shared machine), so the test asserts what
does not: that it ran through, measured what it should, and cleaned up.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from fleet_app.experiment.run import handed_over

ROOT = Path(__file__).resolve().parents[2]


def test_handed_over_counts_a_new_generation_and_a_new_controller_not_newcomers() -> None:
    before = {"cnmpc-1": ((1, 2, 3, 4, 5, 6, 7), 2)}
    after = {"cnmpc-1": ((1, 2, 3, 4, 5), 3), "cnmpc-2": ((6, 7, 8, 9, 10), 3)}
    assert handed_over(before, after) == [1, 2, 3, 4, 5, 6, 7]
    assert handed_over(after, after) == []


@pytest.mark.slow
@pytest.mark.netns
@pytest.mark.dds
@pytest.mark.skipif(
    os.geteuid() != 0 or not (shutil.which("iptables-legacy") or shutil.which("iptables")),
    reason="needs root and iptables",
)
def _still_there(names: list[str]) -> list[str]:
    """Those of the run's robots' namespace and node cgroup (named in its summary) that exist.

    Only the run's own names: other runs on a shared machine make and remove theirs meanwhile.
    """
    places = [Path("/run/netns"), Path("/sys/fs/cgroup/cpu"), Path("/sys/fs/cgroup")]
    return sorted(name for name in names if any((place / name).exists() for place in places))


def test_a_short_experiment_runs_through_measures_and_leaves_nothing(tmp_path: Path) -> None:
    out = tmp_path / "experiment"
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "fleet_app.cli.main",
            "experiment",
            "--schedule",
            "2,4",
            "--phase-seconds",
            "12",
            "--land-seconds",
            "4",
            "--bench-steps",
            "10",
            "--uplink-delay",
            "15",
            "--uplink-jitter",
            "5",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
        cwd=ROOT,
    )
    assert done.returncode in (0, 1), done.stdout[-3000:] + done.stderr[-3000:]
    summary = json.loads((out / "experiment-summary.json").read_text())
    assert summary["checks"]["every_phase_flown"], done.stdout[-2000:]
    numbers = summary["numbers"]
    assert not numbers["missing"], numbers["missing"]
    for name in ("fig5-scheduling", "fig6-tracking", "fig7-delays", "fig8-cpu-vs-solve"):
        assert (out / f"{name}.png").stat().st_size > 0
    uplink = numbers["delays"]["uplink"]
    assert uplink["samples"] > 0 and uplink["median_ms"] >= 15 - 5
    assert numbers["delays"]["round_trip"]["median_ms"] >= (15 - 5) + (20 - 10)
    assert {c.split("@")[0] for c in numbers["controllers"]} == {"cnmpc-1"}
    assert all(c["cpu_cores_mean"] is not None for c in numbers["controllers"].values())
    (migration,) = numbers["migrations"]
    assert migration["agents"] == 4 and migration["moved"] == [1, 2]
    assert summary["settings"]["link_emulator"]["uplink"]["admitted"] > 0
    made = [summary["robots_namespace"], summary["node_cgroup"]]
    assert made[0].startswith("fleet-robots-") and made[1].startswith("fleet-kubepods-"), made
    assert not _still_there(made), "the run removed its robots' namespace and node cgroup"

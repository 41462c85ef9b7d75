"""A shortened `fleet experiment --cluster` (2 -> 4 agents) on the local cluster's real node.

The chart is installed with helm (operator, proxy and planner pods from this checkout's
image), the swarm flies in its own network namespace joined by the veth to the cluster's
namespace, the mission goes through the planner pod over ROS 2, and the operator's CNMPC pods
fly it. Whether the flight passes its checks depends on how busy the machine is, so the test
asserts what does not: the planner scaled the Fleet through both counts (settled, on a
busy machine maybe only after its phase), the pods' container cgroups were read, the delays
were measured through the proxy pod, and nothing is left.
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from real_node_support import image_archive, put_image_on_node

from cnmpc_fleet.contracts import MISSION_ANNOTATION
from cnmpc_fleet.spec.model import FleetSpec
from fleet_app.experiment.cluster_run import (
    NAMESPACE,
    RELEASE,
    airborne_since,
    aligned_start,
    cpu_cores,
    fleet_values,
    handover_from_status,
    local_fleet_spec,
    parse_controller_args,
    settled,
)
from fleet_app.experiment.link import LinkProfile
from fleet_app.experiment.mission import ExperimentMission
from fleet_app.experiment.run import ExperimentSettings
from local_cluster import cpu_weights
from local_cluster import node as real_node
from local_cluster.handle import KubeCluster

ROOT = Path(__file__).resolve().parents[2]


def _robot_namespaces() -> set[str]:
    return {p.name for p in Path("/run/netns").iterdir() if p.name.startswith("fleet-robots-")}


def test_controller_args_and_cpu_quantities_parse() -> None:
    args = ["cnmpc", "--controller", "cnmpc-2", "--agent-ids", "5,6", "--generation", "3"]
    assert parse_controller_args(args) == ("cnmpc-2", (5, 6), 3)
    assert parse_controller_args(["proxy", "--fleet", "x"]) is None
    assert cpu_cores("500m") == 0.5 and cpu_cores("1.5") == 1.5 and cpu_cores(None) == 0.0


def test_the_release_values_put_the_fleet_on_the_real_node_as_values_local_says(
    tmp_path: Path,
) -> None:
    settings = ExperimentSettings(
        FleetSpec(), ExperimentMission(schedule=(2, 4), phase_seconds=25.0), LinkProfile(), tmp_path
    )
    values = fleet_values(settings, None)
    spec = values["fleet"]["spec"]
    assert spec["agents"] == 2
    local_pods = local_fleet_spec()["pods"]
    assert {k: spec["pods"][k] for k in local_pods} == local_pods, "values-local.yaml's pods"
    assert spec["pods"]["nodeSelector"] == real_node.NODE_SELECTOR
    assert spec["resources"]["cpuMax"] == 0.5, "values-local.yaml's Eq. 1-2 constants"
    assert values["planner"]["crossEvery"] == 5.0
    assert fleet_values(settings, {"cpuMin": 0.2})["fleet"]["spec"]["resources"] == {"cpuMin": 0.2}


def test_a_change_is_settled_only_with_every_controller_ready_for_the_count() -> None:
    status = {
        "agents": 4,
        "assignmentGeneration": 2,
        "controllers": [
            {
                "name": "cnmpc-1",
                "agents": [1, 2, 3, 4],
                "generation": 2,
                "replicas": 1,
                "readyReplicas": 0,
            },
        ],
    }
    assert not settled(status, 4)
    status["controllers"][0]["readyReplicas"] = 1
    assert settled(status, 4) and not settled(status, 2) and not settled(None, 4)
    handover = handover_from_status(status, 1.5)
    assert handover.agents == 4 and handover.controllers == {"cnmpc-1": ((1, 2, 3, 4), 2)}


def test_the_mission_starts_on_the_planners_crossing_step() -> None:
    """Phase ends then fall on step boundaries: never in the middle of a 1.5 m swap."""
    assert aligned_start(100.0, 113.5, 6.0) == 118.0
    assert aligned_start(100.0, 118.0, 6.0) == 118.0, "already on a boundary"
    assert aligned_start(100.0, 99.0, 6.0) == 100.0, "not airborne yet: its take-off"
    assert aligned_start(100.0, 113.5, 0.0) == 113.5, "no crossing"
    state = {MISSION_ANNOTATION: json.dumps({"phase": "airborne", "airborneSince": 100.5})}
    assert airborne_since(state) == 100.5
    assert airborne_since({MISSION_ANNOTATION: json.dumps({"phase": "grounded"})}) is None
    assert airborne_since({MISSION_ANNOTATION: "not json"}) is None
    assert airborne_since({}) is None


@pytest.mark.cluster
@pytest.mark.slow
@pytest.mark.dds
@pytest.mark.netns
@pytest.mark.timeout(1500)
def test_a_short_cluster_experiment_flies_with_the_operators_pods(
    kube_cluster: KubeCluster, tmp_path: Path
) -> None:
    put_image_on_node(kube_cluster)  # fails clearly when this checkout's image is not built
    robots_before = _robot_namespaces()  # other runs' on this shared machine
    out = tmp_path / "experiment"
    done = subprocess.run(
        [
            sys.executable, "-m", "fleet_app.cli.main", "experiment", "--cluster",
            "--schedule", "2,4", "--phase-seconds", "25", "--land-seconds", "5",
            "--bench-steps", "0", "--ready-timeout", "400",
            "--uplink-delay", "15", "--uplink-jitter", "5", "--out", str(out),
            *(["--image-archive", str(given)] if (given := image_archive()) else []),
        ],
        capture_output=True, text=True, timeout=1400, check=False, cwd=ROOT,
        env={**os.environ, "ROS_DOMAIN_ID": "0"},
    )  # fmt: skip
    tail = done.stdout[-3000:] + done.stderr[-3000:]
    assert done.returncode in (0, 1), tail
    summary_file = out / "experiment-summary.json"
    assert summary_file.exists(), f"no summary written\n{tail}"
    summary = json.loads(summary_file.read_text())
    flown = summary["settings"]["changes_completed_at"]
    assert [agents for agents, _ in flown] == [2, 4], tail
    numbers = summary["numbers"]
    uplink = numbers["delays"]["uplink"]
    assert uplink["samples"] > 0 and uplink["median_ms"] >= 15 - 5, numbers["delays"]
    controllers = numbers["controllers"]
    assert {c.split("@")[0] for c in controllers} == {"cnmpc-1"}, controllers
    assert all(c["cpu_cores_mean"] is not None for c in controllers.values()), controllers
    (migration,) = numbers["migrations"]
    assert migration["agents"] == 4, migration
    for name in ("fig6-tracking", "fig7-delays", "fig8-cpu-vs-solve"):
        assert (out / f"{name}.png").stat().st_size > 0
    assert any(p.name.startswith(f"{RELEASE}-operator") for p in (out / "pod-logs").iterdir())
    left = kube_cluster.kubectl("get", "deploy", "-n", NAMESPACE, "-o", "name", check=False)
    assert RELEASE not in left.stdout, "helm uninstall removed the release"
    robots_netns = summary["robots_namespace"]
    assert robots_netns.startswith("fleet-robots-") and robots_netns not in robots_before
    assert robots_netns not in _robot_namespaces(), "the run removed its robots' namespace"
    weights = summary["cpu_weights"]  # as the kernel held them during the run
    assert weights["pods"] >= cpu_weights.PODS_FLOOR, weights
    assert weights["robots"] is not None and weights["control"] is not None, weights
    robots = cpu_weights.group(kube_cluster.info.state_dir, "robots", 0)
    assert cpu_weights.shares_of(robots) is None, "the run removed the robots' cgroup"
    (gaps,) = summary["command_gaps_at_migrations"]
    assert set(gaps) == {"handover", "in_generation"}, gaps
    assert summary["failsafe_causes"] is not None and "stale_answer" in summary["ignored_commands"]
    assert len(summary["load_average"]["start"]) == 3
    cores = summary["cores_check"]  # 2 -> 4 at agentMax 2: the limits against this machine
    assert [p["agents"] for p in cores["phases"]] == [2, 4] and cores["cores"] == os.cpu_count()
    assert len(cores["lines"]) == 2 and "during the migration from 2" in cores["lines"][1]
    last = [c for c in numbers["controllers"].values() if sorted(c["agents"]) != [1, 2]]
    # the check uses the Fleet's own constants (values-local's): its limits are the pods' quotas
    assert cores["phases"][1]["limit_cores"] == pytest.approx(
        sum(c["cpu_limit_cores"] for c in last), abs=0.011
    ), (cores, numbers["controllers"])


def test_kill_driver_at_is_refused_without_a_standby_replica() -> None:
    done = subprocess.run(
        [sys.executable, "-m", "fleet_app.cli.main", "experiment", "--cluster",
         "--kill-driver-at", "5"],
        capture_output=True, text=True, timeout=120, check=False, cwd=ROOT,
    )  # fmt: skip
    assert done.returncode == 2, done.stdout + done.stderr
    assert "--kill-driver-at needs --replicas 2" in done.stderr


def test_replicated_controllers_use_the_nodes_bridge(tmp_path: Path) -> None:
    """Two replicas of one controller need their own IPs: on the host network both would
    need the same hostPort, and the one real node takes one."""
    mission = ExperimentMission(schedule=(4,), phase_seconds=30.0)
    for replicas, network in ((1, "host"), (2, "pod")):
        spec = dataclasses.replace(FleetSpec(agents=4), replicas=replicas)
        settings = ExperimentSettings(spec, mission, LinkProfile(), tmp_path)
        pods = fleet_values(settings, None)["fleet"]["spec"]["pods"]
        assert pods.get("network", "host") == network, pods


KILL_AT = 15.0
"""Mission time of the SIGKILL: the pods of both replicas are Ready and the agents airborne."""
AFTER_KILL = 5.0
"""Seconds after the SIGKILL in which no agent may enter a failsafe or come closer than rSafe."""


@pytest.mark.cluster
@pytest.mark.slow
@pytest.mark.dds
@pytest.mark.netns
@pytest.mark.timeout(1500)
def test_sigkill_of_the_driving_replica_on_the_real_node_keeps_every_agent_flying(
    kube_cluster: KubeCluster, tmp_path: Path
) -> None:
    """Hot standby on the real node (issue 13, item 8): ``spec.replicas: 2``, two CNMPC pods
    of one controller on the node's bridge, the proxy pod (the chart's args, its
    ``--instance-failover``) forwarding one per agent. At ``KILL_AT`` every process of the pod
    driving agent 1 gets SIGKILL: its agents get the warm replica's commands before they would
    hold, none holds, and no pair comes closer than rSafe. The gap is measured in the
    simulator's record and printed against two control periods; the assertions leave room
    for a busy machine (holdAfter), not for a hold."""
    put_image_on_node(kube_cluster)
    out = tmp_path / "experiment"
    done = subprocess.run(
        [
            sys.executable, "-m", "fleet_app.cli.main", "experiment", "--cluster",
            "--schedule", "4", "--phase-seconds", "30", "--land-seconds", "5",
            "--replicas", "2", "--kill-driver-at", str(KILL_AT),
            "--bench-steps", "0", "--ready-timeout", "400", "--out", str(out),
            *(["--image-archive", str(given)] if (given := image_archive()) else []),
        ],
        capture_output=True, text=True, timeout=1400, check=False, cwd=ROOT,
        env={**os.environ, "ROS_DOMAIN_ID": "0"},
    )  # fmt: skip
    tail = done.stdout[-3000:] + done.stderr[-3000:]
    assert done.returncode in (0, 1), tail
    summary = json.loads((out / "experiment-summary.json").read_text())
    killed = summary["killed_driver"]
    assert killed is not None and killed["agents"] == [1, 2, 3, 4], tail
    sampling = FleetSpec().nmpc.sampling_time
    gap, missed = killed["largest_command_gap_s"], killed["missed_cycles"]
    print(
        f"SIGKILL of {killed['pod']} at t={killed['mission_time']} s: largest command gap "
        f"{gap} s ({gap / sampling:.2f} control periods), {missed} missed periods over 4 "
        f"agents; min separation {summary['min_pairwise_distance_m']} m; "
        f"failsafe events {summary['failsafe_events']}"
    )
    hold_after = FleetSpec().failsafe.hold_after
    assert 0 < gap < hold_after, f"an agent went without commands for {gap} s\n{tail}"
    # The kill's consequences (a busy machine can starve the pods at any time of the flight:
    # the whole flight's numbers are printed, the window after the kill is asserted).
    at = killed["sim_time"]
    after = [e for e in summary["failsafe_events"] if at - 0.5 <= e["time"] <= at + AFTER_KILL]
    assert after == [], f"an agent entered a failsafe after the kill: {after}\n{tail}"
    record = np.load(out / "sim-record.npz")
    window = (record["distance_time"] >= at) & (record["distance_time"] <= at + AFTER_KILL)
    closest = float(np.nanmin(record["min_distance"][window]))
    print(f"closest pair within {AFTER_KILL} s after the kill: {closest:.3f} m")
    assert closest >= summary["r_safe"], tail
    # One second after the kill the warm replica drives; later the proxy may fail back to the
    # restarted container (it does when the new driver is once 0.15 s late): both are healthy.
    survivor = set(killed["drivers_after_kill"].values())
    assert killed["instance"] not in survivor, killed
    assert killed["proxy_failovers"] >= 1, killed

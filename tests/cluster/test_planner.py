"""The mission planner against the real control plane, the real operator and real DDS.

A user node publishes the mission topics; the planner patches the Fleet, the operator
reshapes the controllers, and the planner republishes the operator's assignment and the
agents' references on DDS.
"""

from __future__ import annotations

import json
import threading
from pathlib import Path
from typing import Any

import pytest
from kubernetes import config
from operator_support import OperatorProcess, apply_fleet, fleet_status, wait_until

from cnmpc_fleet.ros.fleet_msgs import Assignment
from cnmpc_fleet.ros.msgs import Header, MultiDOFJointTrajectory, Odometry, String, UInt32
from cnmpc_fleet.ros.transport import LATCHED, Transport, open_transport
from local_cluster.handle import KubeCluster
from mission_planner.formation import Crossing
from mission_planner.kube import FleetClient
from mission_planner.mission import Mission, Phase
from mission_planner.node import PlannerNode

pytestmark = [pytest.mark.cluster, pytest.mark.dds]
ROOT = Path(__file__).resolve().parents[2]
FLEET = "mission"


class User:
    """The user's ROS node: mission commands out, what the planner publishes in."""

    def __init__(self, transport: Transport) -> None:
        self.transport = transport
        self.assignments: list[Assignment] = []
        self.states: list[str] = []
        self.references: dict[int, MultiDOFJointTrajectory] = {}
        self.desired = transport.publisher("/fleet/mission/desired_agents", UInt32)
        self.command = transport.publisher("/fleet/mission/command", String)
        transport.subscribe("/fleet/assignment", Assignment, self.assignments.append, LATCHED)
        transport.subscribe(
            "/fleet/mission/state", String, lambda m: self.states.append(m.data), LATCHED
        )
        self.odometry = {
            agent: transport.publisher(f"/uav{agent}/odometry", Odometry) for agent in range(1, 8)
        }
        for agent in range(1, 8):
            transport.subscribe(
                f"/uav{agent}/reference",
                MultiDOFJointTrajectory,
                lambda msg, a=agent: self.references.__setitem__(a, msg),
            )

    def send_until(self, send: Any, done: Any, what: str) -> None:
        """Publish until ``done()`` (volatile topics: the first sample may precede matching)."""

        def sent_and_done() -> bool:
            send()
            return bool(done())

        wait_until(sent_and_done, 60, what)

    def report(self, positions: dict[int, tuple[float, float, float]]) -> None:
        for agent, (x, y, z) in positions.items():
            msg = Odometry(header=Header(frame_id="world"), child_frame_id=f"uav{agent}/base_link")
            msg.pose.pose.position.x, msg.pose.pose.position.y, msg.pose.pose.position.z = x, y, z
            self.odometry[agent].publish(msg)

    def target(self, agent: int) -> tuple[float, float, float] | None:
        msg = self.references.get(agent)
        if msg is None:
            return None
        t = msg.points[0].transforms[0].translation
        return t.x, t.y, t.z


def test_the_planner_scales_the_fleet_republishes_the_assignment_and_flies_the_mission(
    kube_cluster: KubeCluster, namespace: str, tmp_path: Path
) -> None:
    cluster = kube_cluster
    apply_fleet(cluster, namespace, FLEET, {"agents": 4, "agentMax": 7})
    operator = OperatorProcess(cluster.kubeconfig, namespace, tmp_path / "operator.log").start()
    api = config.new_client_from_config(config_file=str(cluster.kubeconfig))
    planner_transport = open_transport("test_mission_planner")
    user_transport = open_transport("test_mission_user")
    planner = PlannerNode(
        planner_transport, FleetClient(namespace, FLEET, api), Mission(altitude=1.2), rate=5.0
    )
    thread = threading.Thread(target=planner.run, daemon=True)
    thread.start()
    try:
        user = User(user_transport)
        wait_until(lambda: user.assignments and user.assignments[-1].generation >= 1, 60,
                   "the operator's first assignment republished")  # fmt: skip

        user.send_until(
            lambda: user.desired.publish(UInt32(7)),
            lambda: fleet_status(cluster, namespace, FLEET).get("assignmentGeneration") == 2,
            "spec.agents patched to 7 and the operator's new assignment",
        )
        spec = cluster.kubectl_json("-n", namespace, "get", "fleet", FLEET)["spec"]
        assert spec["agents"] == 7
        status = fleet_status(cluster, namespace, FLEET)
        wait_until(lambda: user.assignments[-1].generation == 2, 30, "generation 2 republished")
        latest = user.assignments[-1]
        assert latest.fleet == FLEET
        assert [(c.name, c.agents, c.generation) for c in latest.controllers] == [
            (c["name"], c["agents"], c["generation"]) for c in status["controllers"]
        ]

        user.desired.publish(UInt32(1_000_000))  # out of the spec's range: refused
        wait_until(lambda: planner.counters.refused >= 1, 30, "the bad count refused")
        assert cluster.kubectl_json("-n", namespace, "get", "fleet", FLEET)["spec"]["agents"] == 7

        ground = {agent: (1.5 * (agent - 1), 0.0, 0.02) for agent in range(1, 8)}
        user.send_until(
            lambda: (user.report(ground), user.command.publish(String("takeoff"))),
            lambda: all(user.target(a) for a in range(1, 8)),
            "references for all seven after takeoff",
        )
        for agent in range(1, 8):
            assert user.target(agent) == pytest.approx((1.5 * (agent - 1), 0.0, 1.2))
        assert wait_until(lambda: user.states and user.states[-1] == "airborne", 30, "airborne")

        planner.stop()  # a restart while airborne: the mission comes back from the Fleet
        thread.join(timeout=10)
        planner.close()
        annotations = cluster.kubectl_json("-n", namespace, "get", "fleet", FLEET)["metadata"][
            "annotations"
        ]
        assert json.loads(annotations["cnmpc.io/mission-state"])["phase"] == "airborne"
        planner = PlannerNode(
            planner_transport, FleetClient(namespace, FLEET, api), Mission(altitude=1.2), rate=5.0
        )
        thread = threading.Thread(target=planner.run, daemon=True)
        thread.start()
        user.references.clear()
        wait_until(lambda: all(user.target(a) for a in range(1, 8)), 30, "references again")
        assert planner.mission.phase is Phase.AIRBORNE
        assert user.target(3) == pytest.approx((3.0, 0.0, 1.2)), "the same anchors"

        aloft = {agent: (x, y, 1.2) for agent, (x, y, _) in ground.items()}
        user.send_until(
            lambda: (user.report(aloft), user.command.publish(String("land"))),
            lambda: user.target(1) is not None and user.target(1)[2] == 0.0,  # type: ignore[index]
            "landing references",
        )
        user.send_until(
            lambda: user.report(ground),
            lambda: planner.mission.phase is Phase.GROUNDED,
            "grounded once every agent is down",
        )
    finally:
        planner.stop()
        thread.join(timeout=10)
        planner.close()
        planner_transport.close()
        user_transport.close()
        operator.stop()


def test_a_garbled_mission_annotation_is_ignored_and_replaced(
    kube_cluster: KubeCluster, namespace: str
) -> None:
    cluster = kube_cluster
    apply_fleet(cluster, namespace, FLEET, {"agents": 2})
    cluster.kubectl(
        "-n", namespace, "annotate", "fleet", FLEET, "cnmpc.io/mission-state={not json"
    )  # fmt: skip
    api = config.new_client_from_config(config_file=str(cluster.kubeconfig))
    with open_transport("test_mission_garbled") as transport:
        planner = PlannerNode(transport, FleetClient(namespace, FLEET, api), Mission())
        planner.step()
        planner.close()
    assert planner.counters.refused == 1 and planner.mission.phase is Phase.GROUNDED
    annotations = cluster.kubectl_json("-n", namespace, "get", "fleet", FLEET)["metadata"][
        "annotations"
    ]
    assert json.loads(annotations["cnmpc.io/mission-state"]) == {"anchors": {}, "phase": "grounded"}


def test_with_crossing_row_neighbours_trade_places_only_within_one_controller(
    kube_cluster: KubeCluster, namespace: str, tmp_path: Path
) -> None:
    """agentMax 1: every agent has its own controller, so nobody may cross; agentMax 7: 1<->2."""
    cluster = kube_cluster
    apply_fleet(cluster, namespace, FLEET, {"agents": 2, "agentMax": 1})
    operator = OperatorProcess(cluster.kubeconfig, namespace, tmp_path / "operator.log").start()
    api = config.new_client_from_config(config_file=str(cluster.kubeconfig))
    planner_transport = open_transport("test_crossing_planner")
    user_transport = open_transport("test_crossing_user")
    mission = Mission(altitude=1.0, crossing=Crossing(step_seconds=2.0))
    planner = PlannerNode(planner_transport, FleetClient(namespace, FLEET, api), mission, rate=5.0)
    thread = threading.Thread(target=planner.run, daemon=True)
    thread.start()
    try:
        user = User(user_transport)
        wait_until(lambda: user.assignments and len(user.assignments[-1].controllers) == 2, 60,
                   "two one-agent controllers")  # fmt: skip
        ground = {1: (0.0, 0.0, 0.02), 2: (1.5, 0.0, 0.02)}
        user.send_until(
            lambda: (user.report(ground), user.command.publish(String("takeoff"))),
            lambda: user.target(1) and user.target(2),
            "references after takeoff",
        )
        seen_apart: set[tuple[float, float, float] | None] = set()
        for _ in range(50):  # 10 s: every step of the crossing, apart
            seen_apart.add(user.target(1))
            threading.Event().wait(0.2)
        assert seen_apart == {(0.0, 0.0, 1.0)}, "two controllers' agents never cross"

        apply_fleet(cluster, namespace, FLEET, {"agents": 2, "agentMax": 7})
        wait_until(lambda: len(user.assignments[-1].controllers) == 1, 60, "one controller")
        wait_until(lambda: user.target(1) == pytest.approx((1.5, 0.0, 1.0)), 30,
                   "agent 1 sent to agent 2's place")  # fmt: skip
        wait_until(lambda: user.target(1) == pytest.approx((0.0, 0.0, 1.0)), 30,
                   "and back home")  # fmt: skip
    finally:
        planner.stop()
        thread.join(timeout=10)
        planner.close()
        planner_transport.close()
        user_transport.close()
        operator.stop()

"""The planner follows an agent's odometry only while the mission needs its position."""

from __future__ import annotations

from typing import Any

from cnmpc_fleet.ros.msgs import Odometry, Point, Pose, PoseWithCovariance, String
from mission_planner.formation import Crossing
from mission_planner.mission import Mission, Phase
from mission_planner.node import PlannerNode
from udp_proxy.loopback_transport import LoopbackTransport


class _Fleets:
    """One Fleet of ``agents`` agents, all on one controller."""

    name = "alpha"

    def __init__(self, agents: int) -> None:
        self.agents = agents

    def get(self) -> dict[str, Any]:
        status = {
            "assignmentGeneration": 1,
            "controllers": [
                {"name": "cnmpc-1", "agents": list(range(1, self.agents + 1)), "generation": 1}
            ],
        }
        return {"metadata": {}, "spec": {"agents": self.agents}, "status": status}

    def set_agents(self, agents: int) -> None:
        self.agents = agents

    def set_mission_state(self, text: str) -> None:
        """The mission annotation; not read back here."""


def _odometry(transport: LoopbackTransport, agent: int, x: float, z: float) -> None:
    pose = PoseWithCovariance(pose=Pose(position=Point(x=x, z=z)))
    transport.deliver(f"/uav{agent}/odometry", Odometry(pose=pose), latched=False)


def _subscribed(transport: LoopbackTransport, agents: range) -> list[int]:
    return [a for a in agents if transport.count(f"/uav{a}/odometry", subscribers=True)]


def test_needs_position_only_grounded_landing_or_unanchored() -> None:
    mission = Mission()
    assert mission.needs_position(1)
    mission.observe(1, (0.0, 0.0, 0.0))
    assert mission.command("takeoff") is None
    assert not mission.needs_position(1)
    assert mission.needs_position(2)  # joined later: no anchor yet
    mission.drop_position(1)
    assert 1 not in mission.positions and mission.anchors[1] == (0.0, 0.0)
    assert mission.command("land") is None
    assert mission.needs_position(1)


def test_anchored_agents_are_not_followed_while_airborne_and_landing_waits_for_fresh_odometry() -> (
    None
):
    transport = LoopbackTransport()
    fleets = _Fleets(3)
    node = PlannerNode(transport, fleets, Mission())
    node.step()
    assert node.followed == [1, 2, 3]
    for agent in (1, 2, 3):
        _odometry(transport, agent, 2.0 * agent, 0.0)
    transport.deliver("/fleet/mission/command", String("takeoff"), latched=False)
    node.step()  # takes off: every agent anchored where it stood
    assert node.mission.phase is Phase.AIRBORNE
    assert node.followed == [] and _subscribed(transport, range(1, 4)) == []
    assert node.mission.positions == {}  # the ground positions are not kept

    # a ground sample queued before the subscription closed is not taken as current
    node._inbox.append(("odometry", 1, Odometry()))
    node.step()
    assert 1 not in node.mission.positions

    fleets.agents = 4  # a fourth agent joins: followed until anchored
    node.step()
    assert node.followed == [4]
    _odometry(transport, 4, 8.0, 1.0)
    node.step()
    assert node.mission.anchors[4] == (8.0, 0.0) and node.followed == []

    transport.deliver("/fleet/mission/command", String("land"), latched=False)
    node.step()
    assert node.mission.phase is Phase.LANDING and node.followed == [1, 2, 3, 4]
    node.step()
    assert node.mission.phase is Phase.LANDING  # no fresh odometry yet: not grounded
    for agent in (1, 2, 3):
        _odometry(transport, agent, 2.0 * agent, 0.02)
    node.step()
    assert node.mission.phase is Phase.LANDING  # agent 4 is not down yet
    _odometry(transport, 4, 8.0, 0.03)
    node.step()
    assert node.mission.phase is Phase.GROUNDED
    node.close()


def test_a_fleet_that_shrinks_closes_the_leaving_agents_odometry() -> None:
    transport = LoopbackTransport()
    fleets = _Fleets(3)
    node = PlannerNode(transport, fleets, Mission())
    node.step()
    fleets.agents = 2
    node.step()
    assert node.followed == [1, 2] and _subscribed(transport, range(1, 4)) == [1, 2]
    node.close()


def test_the_planner_holds_every_target_while_the_fleet_migrates() -> None:
    """The Fleet's status drives the hold: no reference moves while a controller does not
    run its assignment yet (``Progressing``), and the crossing resumes at the next step."""

    class _Migrating(_Fleets):
        progressing = False

        def get(self) -> dict[str, Any]:
            fleet = super().get()
            fleet["status"]["agents"] = self.agents
            fleet["status"]["conditions"] = [
                {"type": "Progressing", "status": str(self.progressing)}
            ]
            return fleet

    transport = LoopbackTransport()
    fleets = _Migrating(2)
    clock = [0]
    node = PlannerNode(
        transport, fleets, Mission(crossing=Crossing(6.0)), clock_ns=lambda: clock[0]
    )
    node.step()
    _odometry(transport, 1, 0.0, 0.0)
    _odometry(transport, 2, 1.5, 0.0)
    transport.deliver("/fleet/mission/command", String("takeoff"), latched=False)

    def at(seconds: float) -> dict[int, tuple[float, float, float]]:
        clock[0] = int(seconds * 1e9)
        node.step()
        return dict(node.targets)

    home = at(0.0)
    swapped = at(7.0)
    assert swapped == {1: home[2], 2: home[1]}
    fleets.progressing = True
    assert at(8.0) == swapped
    assert at(13.0) == swapped, "step 2 would have sent them home"
    fleets.progressing = False
    assert at(14.0) == swapped, "step 2 began while the fleet migrated"
    assert at(19.0) == swapped, "step 3 began after it, but a held swap ends at home"
    assert at(25.0) == home, "step 4: home"
    assert at(31.0) == swapped, "and the crossing goes on"
    node.close()

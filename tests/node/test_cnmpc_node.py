"""The CNMPC node over rclpy (Fast DDS) on loopback: odometry in, commands out."""

from __future__ import annotations

import itertools
import threading
import time
import urllib.request
from collections.abc import Iterator

import pytest

from cnmpc_fleet.http.probes import ProbeServer
from cnmpc_fleet.ros import Transport, open_transport
from cnmpc_fleet.ros.fleet_msgs import AttitudeThrustCommand, ControllerStatus
from cnmpc_fleet.ros.msgs import (
    Header,
    Odometry,
    Point,
    Pose,
    PoseWithCovariance,
    Time,
)
from cnmpc_fleet.spec.model import NmpcSpec
from cnmpc_node import native
from cnmpc_node.controller import CnmpcController
from cnmpc_node.node import CnmpcNode, NodeIdentity
from cnmpc_node.ros_messages import time_from_seconds

pytestmark = [pytest.mark.dds, pytest.mark.slow]
AGENTS = (3, 4)


@pytest.fixture
def transports() -> Iterator[tuple[Transport, Transport]]:
    node_side = open_transport("cnmpc_test_node")
    peer = open_transport("cnmpc_test_peer")
    yield node_side, peer
    peer.close()
    node_side.close()


def odometry(agent: int, stamp: Time) -> Odometry:
    position = Point(x=2.0 * agent, y=0.0, z=1.0)
    return Odometry(
        header=Header(stamp=stamp, frame_id="world"),
        child_frame_id=f"uav{agent}/base_link",
        pose=PoseWithCovariance(pose=Pose(position=position)),
    )


def test_node_commands_its_agents_every_sample_from_received_odometry(
    transports: tuple[Transport, Transport], monkeypatch: pytest.MonkeyPatch
) -> None:
    # what `native.load` was asked for is per process (one controller per pod); this node
    # shares the test session's process, so it starts from an empty record: the functions
    # other tests loaded (their horizons not built) would make its metric say "mixed"
    monkeypatch.setattr(native, "_loaded", {})
    node_side, peer = transports
    spec = NmpcSpec(time_budget=60.0)  # behaviour, not speed: no solve becomes a fallback
    controller = CnmpcController(spec, AGENTS, late_safe=True)  # as `fleet cnmpc` runs
    node = CnmpcNode(NodeIdentity("cnmpc-7", AGENTS, 3), node_side, controller)
    node.start()
    received: dict[int, list[AttitudeThrustCommand]] = {agent: [] for agent in AGENTS}
    statuses: list[ControllerStatus] = []
    for agent in AGENTS:
        peer.subscribe(
            f"/uav{agent}/command",
            AttitudeThrustCommand,
            lambda msg, agent=agent: received[agent].append(msg),
        )
    peer.subscribe("/fleet/controller_status", ControllerStatus, statuses.append)
    publishers = {a: peer.publisher(f"/uav{a}/odometry", Odometry) for a in AGENTS}
    probes = ProbeServer(
        "127.0.0.1", 0, healthy=node.healthy, ready=lambda: node.ready, metrics=node.metrics
    ).start()
    stop = threading.Event()

    def feed() -> None:
        while not stop.wait(0.02):
            stamp = time_from_seconds(time.time())
            for agent, publisher in publishers.items():
                publisher.publish(odometry(agent, stamp))

    feeder = threading.Thread(target=feed, daemon=True)
    feeder.start()
    loop = threading.Thread(target=node.run, daemon=True)
    deadline = time.monotonic() + 30
    while publishers[3].subscription_count() == 0 and time.monotonic() < deadline:
        time.sleep(0.05)
    loop.start()
    try:
        deadline = time.monotonic() + 60
        while min(len(v) for v in received.values()) < 30 and time.monotonic() < deadline:
            time.sleep(0.1)
        ready = urllib.request.urlopen(f"http://127.0.0.1:{probes.port}/readyz").status
        metrics = urllib.request.urlopen(f"http://127.0.0.1:{probes.port}/metrics").read()
    finally:
        node.stop()
        stop.set()
        loop.join(timeout=10)
        probes.close()
    for agent in AGENTS:
        commands = received[agent]
        assert len(commands) >= 30, f"agent {agent}: {len(commands)} commands"
        assert {c.controller_id for c in commands} == {"cnmpc-7"}
        assert {c.generation for c in commands} == {3}
        assert all(c.agent_id == agent for c in commands)
        stamps = [c.header.stamp.sec + c.header.stamp.nanosec * 1e-9 for c in commands]
        assert all(b > a for a, b in itertools.pairwise(stamps))
        # At most one command per period (a slow machine skips periods, never adds any);
        # how close the loop keeps to the period is speed, measured by `fleet bench solver`.
        assert len(stamps) - 1 <= (stamps[-1] - stamps[0]) / spec.sampling_time + 1
        late = commands[-1]
        assert late.odometry_stamp.sec > 0, "commands echo the odometry they used"
        assert 0.0 < late.thrust < 20.0
    assert ready == 200 and node.ready
    assert b"cnmpc_solves_total" in metrics and b'controller="cnmpc-7"' in metrics
    assert b"# TYPE cnmpc_solve_seconds histogram" in metrics
    assert b'cnmpc_solve_seconds_count{controller="cnmpc-7"}' in metrics
    assert statuses and statuses[-1].controller_id == "cnmpc-7"
    # agents holding where they are (no references) are not stalled: nothing left to go
    assert b'cnmpc_stalled{controller="cnmpc-7"} 0' in metrics
    assert not statuses[-1].stalled and statuses[-1].no_progress_seconds == 0.0
    # 1 exactly when the solver's rollouts were built (`make build-native`; the image's too)
    built = all(native.is_built(f) for f in native.solver_functions(spec.horizon)) and all(
        native.kernel_path(name).exists() for name in native.KERNELS
    )
    assert f'cnmpc_compiled_rollouts{{controller="cnmpc-7"}} {int(built)}'.encode() in metrics

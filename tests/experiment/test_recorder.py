"""The experiment's recorder: tracking error from polled odometry, against the references.

The ROS side is the in-process loopback transport (no DDS); the recorder's own sampling
thread takes the odometry, so the test waits for it (generous bounds, no timing asserts).
"""

from __future__ import annotations

import math
import time

from cnmpc_fleet.ros.msgs import (
    Header,
    MultiDOFJointTrajectory,
    MultiDOFJointTrajectoryPoint,
    Odometry,
    Point,
    Pose,
    PoseWithCovariance,
    Transform,
    Vector3,
)
from cnmpc_node.ros_messages import time_from_seconds
from fleet_app.experiment.mission import ExperimentMission
from fleet_app.experiment.recorder import ExperimentRecorder
from udp_proxy.loopback_transport import LoopbackTransport

START = 1_700_000_000.0


def odometry(stamp: float, x: float) -> Odometry:
    return Odometry(
        header=Header(stamp=time_from_seconds(stamp), frame_id="world"),
        pose=PoseWithCovariance(pose=Pose(position=Point(x, 0.0, 1.0))),
    )


def reference(x: float) -> MultiDOFJointTrajectory:
    point = MultiDOFJointTrajectoryPoint(transforms=[Transform(translation=Vector3(x, 0.0, 1.0))])
    return MultiDOFJointTrajectory(points=[point])


def wait_for(predicate, what: str) -> None:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + 30.0
    while not predicate():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.01)


def test_the_recorder_bins_each_agents_polled_odometry_against_its_reference() -> None:
    transport = LoopbackTransport()
    mission = ExperimentMission(schedule=(2,), phase_seconds=10.0, land_seconds=0.0)
    recorder = ExperimentRecorder(transport, mission, follow_references=True)
    try:
        feeds = {a: transport.publisher(f"/uav{a}/odometry", Odometry) for a in (1, 2)}
        references = {
            a: transport.publisher(f"/uav{a}/reference", MultiDOFJointTrajectory) for a in (1, 2)
        }
        feeds[1].publish(odometry(START - 5.0, 0.0))
        wait_for(lambda: recorder.first_odometry_stamp is not None, "the first odometry")
        assert recorder.first_odometry_stamp == START - 5.0
        assert recorder.record().tracking.time == [], "before the start nothing is tracked"
        recorder.start(START)
        references[1].publish(reference(1.0))
        references[2].publish(reference(5.0))
        # two samples in step 3 (the last one counts), one in step 4; agent 2 in step 4
        feeds[1].publish(odometry(START + 0.31, 0.0))
        feeds[1].publish(odometry(START + 0.35, 0.5))
        feeds[1].publish(odometry(START + 0.42, 1.0))
        feeds[2].publish(odometry(START + 0.45, 2.0))
        feeds[2].publish(odometry(START + 11.0, 2.0))  # after the mission: not kept
        wait_for(lambda: 2 in recorder.record().tracking.error, "agent 2's sample")
    finally:
        recorder.close()
    tracking = recorder.record().tracking
    assert tracking.time == [0.3, 0.4]
    assert tracking.error[1] == [0.5, 0.0]
    assert math.isnan(tracking.error[2][0]) and tracking.error[2][1] == 3.0

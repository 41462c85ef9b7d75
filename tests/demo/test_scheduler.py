"""The local scheduler with real `fleet cnmpc` processes on DDS: readiness, failure, cleanup."""

from __future__ import annotations

import dataclasses
import signal
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from cnmpc_fleet.ros.fleet_msgs import Assignment
from cnmpc_fleet.ros.msgs import Header, Odometry, Time
from cnmpc_fleet.ros.transport import LATCHED, Transport, open_transport
from cnmpc_fleet.spec.model import FleetSpec
from fleet_app.demo.scheduler import LocalScheduler, SchedulerError

pytestmark = [pytest.mark.slow, pytest.mark.dds]
READY_TIMEOUT = 600.0
"""Wall seconds a controller process may take to start (imports, solver build, warm-up,
first solve): behaviour, not speed, so generous enough for a machine as loaded as it gets."""


@pytest.fixture
def transport() -> Iterator[Transport]:
    with open_transport("test_local_scheduler") as node:
        yield node


def hover_odometry(transport: Transport, agents: list[int], stop: threading.Event) -> None:
    """Agents hovering at 1 m, reported at 20 Hz until ``stop``."""
    publishers = {a: transport.publisher(f"/uav{a}/odometry", Odometry) for a in agents}
    while not stop.wait(0.05):
        stamp = Time.from_ns(time.time_ns())
        for agent, publisher in publishers.items():
            msg = Odometry(header=Header(stamp=stamp, frame_id="world"))
            msg.pose.pose.position.x = 1.5 * (agent - 1)
            msg.pose.pose.position.z = 1.0
            publisher.publish(msg)


def test_ready_controllers_get_the_assignment_and_a_crash_is_reported(
    transport: Transport, tmp_path: Path
) -> None:
    assignments: list[Assignment] = []
    transport.subscribe("/fleet/assignment", Assignment, assignments.append, LATCHED)
    stop = threading.Event()
    reporter = threading.Thread(target=hover_odometry, args=(transport, [1, 2], stop))
    reporter.start()
    spec = dataclasses.replace(FleetSpec(agents=2), agent_max=2)
    scheduler = LocalScheduler(spec, transport, "t", tmp_path, ready_timeout=READY_TIMEOUT)
    try:
        handover = scheduler.apply(2)
        assert handover.controllers == {"cnmpc-1": ((1, 2), 1)}
        assert handover.started == ("cnmpc-1",) and handover.stopped == ()
        assert scheduler.statuses[("cnmpc-1", 1)].ready

        (controller,) = scheduler.running.values()
        controller.process.send_signal(signal.SIGKILL)
        controller.process.wait(timeout=30)
        with pytest.raises(SchedulerError, match=r"cnmpc-1 \(generation 1\) exited with code -9"):
            scheduler.check_alive()
    finally:
        stop.set()
        reporter.join()
        scheduler.close()
    assert all(c.process.poll() is not None for c in scheduler.started)
    assert assignments and assignments[-1].controllers[0].agents == [1, 2]
    assert (tmp_path / "cnmpc-1-g1.log").stat().st_size > 0


def test_a_controller_that_never_gets_ready_fails_the_handover_and_is_stopped(
    transport: Transport, tmp_path: Path
) -> None:
    spec = dataclasses.replace(FleetSpec(agents=1), agent_max=1)
    scheduler = LocalScheduler(spec, transport, "t", tmp_path, ready_timeout=5)
    try:
        with pytest.raises(SchedulerError, match=r"cnmpc-1 \(generation 1\) not ready after 5 s"):
            scheduler.apply(1)  # nobody reports agent 1's odometry
    finally:
        scheduler.close()
    assert scheduler.running == {}
    (started,) = scheduler.started
    assert started.process.poll() is not None, "the process that never got ready was stopped"

"""A stand-in for the cloud: the command a PD controller sends back for one odometry frame.

Pure. `fleet bench sim` answers every agent with it, and the tests' loopback controller does
the same, so both fly the agents with the onboard position loop (`position.track`) over the
real wire format instead of a CNMPC.
"""

from __future__ import annotations

from sim.agent import yaw_of
from sim.position import Vector3, track
from udp_proxy.wire import CommandFrame, OdometryFrame


def pd_answer(
    frame: OdometryFrame,
    target: Vector3,
    sequence: int,
    now_ns: int,
    generation: int,
    controller_id: str,
) -> CommandFrame:
    """Return the command frame steering ``frame``'s agent to ``target``, echoing ``frame``."""
    command = track(frame.position, frame.velocity, yaw_of(frame.orientation), target)
    return CommandFrame(
        frame.agent_id,
        sequence,
        now_ns,
        command.roll,
        command.pitch,
        command.yaw_rate,
        command.thrust,
        frame.sequence,
        frame.sent_ns,
        now_ns,
        generation,
        controller_id,
    )

"""End-to-end authentication of the controllers' commands (issue 13, F3).

Anyone who can join the cluster's DDS domain can publish on ``/uav<i>/command``. So each
CNMPC signs every command with the fleet's *command key* (a Secret mounted into the CNMPC
pods and the proxy, distinct from the agents' link key), and the proxy forwards only commands
whose tag verifies, that come from the agent's assigned controller and generation, and whose
sequence is above every one it forwarded of that (controller, generation): a DDS participant
without the key can neither forge a command nor replay a captured one.

The tag is HMAC-SHA256 (truncated to 128 bits) over a fixed little-endian layout of every
field that decides what the agent does: agent, controller, generation, sequence, the stamp
of the odometry answered and the four set-points. It travels in ``header.frame_id`` as
``hmac-sha256:<32 hex digits>`` (the command's frame id carries nothing else), so the
message type and every ROS 2 peer stay as they are. Pure: no I/O.
"""

from __future__ import annotations

import hmac
import struct

from cnmpc_fleet.ros.fleet_msgs import AttitudeThrustCommand

TAG_PREFIX = "hmac-sha256:"
TAG_BYTES = 16
DOMAIN = b"cnmpc-fleet command v1\0"
"""Separates command tags from any other use of the same key."""

_LAYOUT = struct.Struct("<I32sQQq4d")
"""agent id, controller id (UTF-8, NUL-padded), generation, sequence, odometry stamp [ns],
roll, pitch, yaw rate, thrust."""

ENV_COMMAND_KEY = "FLEET_COMMAND_KEY"
"""Environment variable with the command key as hex (from the Fleet's Secret)."""
ENV_COMMAND_KEY_FILE = "FLEET_COMMAND_KEY_FILE"
"""Environment variable naming a file with the command key."""


def command_tag(key: bytes, msg: AttitudeThrustCommand) -> str | None:
    """Return the ``header.frame_id`` that authenticates ``msg``, or None if it cannot be
    signed (a field out of its wire range, a controller id over 32 UTF-8 bytes)."""
    try:
        body = _LAYOUT.pack(
            msg.agent_id,
            msg.controller_id.encode("utf-8"),
            msg.generation,
            msg.sequence,
            msg.odometry_stamp.to_ns(),
            msg.roll,
            msg.pitch,
            msg.yaw_rate,
            msg.thrust,
        )
    except (struct.error, UnicodeEncodeError, OverflowError):
        return None
    if len(msg.controller_id.encode("utf-8")) > 32:
        return None
    digest = hmac.digest(key, DOMAIN + body, "sha256")[:TAG_BYTES]
    return TAG_PREFIX + digest.hex()


def sign(key: bytes, msg: AttitudeThrustCommand) -> AttitudeThrustCommand:
    """Put the tag of ``msg`` into its ``header.frame_id`` and return it."""
    tag = command_tag(key, msg)
    if tag is None:
        raise ValueError(f"command for agent {msg.agent_id} cannot be signed")
    msg.header.frame_id = tag
    return msg


def verified(key: bytes, msg: AttitudeThrustCommand) -> bool:
    """Return whether ``msg`` carries the valid tag under ``key`` (constant-time compare)."""
    expected = command_tag(key, msg)
    return expected is not None and hmac.compare_digest(
        expected.encode("ascii"), msg.header.frame_id.encode("utf-8", "replace")
    )

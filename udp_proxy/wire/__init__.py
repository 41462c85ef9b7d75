"""The versioned, authenticated binary frames of the agent <-> proxy UDP tunnel (pure codec).

See README.md beside this module for the byte layout.
"""

from udp_proxy.wire.codec import Receiver, decode, encode, tag, verify
from udp_proxy.wire.drops import DropCounters, DropReason
from udp_proxy.wire.frames import (
    FRAME_SIZES,
    MIN_KEY_BYTES,
    VERSION,
    CommandFrame,
    FailsafeFrame,
    Frame,
    FrameType,
    HelloFrame,
    HelloState,
    LinkReportFrame,
    OdometryFrame,
)
from udp_proxy.wire.keys import (
    ENV_KEY,
    ENV_KEY_FILE,
    LinkKeyError,
    check_key,
    load_key,
    load_optional_key,
)
from udp_proxy.wire.replay import DEFAULT_WINDOW, ReplayWindow, SequenceCounter, initial_sequence

__all__ = [
    "DEFAULT_WINDOW",
    "ENV_KEY",
    "ENV_KEY_FILE",
    "FRAME_SIZES",
    "MIN_KEY_BYTES",
    "VERSION",
    "CommandFrame",
    "DropCounters",
    "DropReason",
    "FailsafeFrame",
    "Frame",
    "FrameType",
    "HelloFrame",
    "HelloState",
    "LinkKeyError",
    "LinkReportFrame",
    "OdometryFrame",
    "Receiver",
    "ReplayWindow",
    "SequenceCounter",
    "check_key",
    "decode",
    "encode",
    "initial_sequence",
    "load_key",
    "load_optional_key",
    "tag",
    "verify",
]

"""Keep Fast DDS on this host's loopback unless the user chose how it discovers peers.

Default Fast DDS binds 0.0.0.0, opens a multicast discovery port and joins 239.255.0.1. Every
`fleet` node (through `open_transport`) therefore selects the shipped profile
`config/fastdds-loopback.xml` when none of the variables in `USER_CHOICES` is set: a cluster pod
sets `ROS_DISCOVERY_SERVER`, a user with a network of robots sets a profile or a discovery range
of their own, and then nothing is changed.

With the profile, `ROS_AUTOMATIC_DISCOVERY_RANGE` is set to `SYSTEM_DEFAULT`, which tells
rmw_fastrtps_cpp to leave discovery to the profile. `LOCALHOST` would look more natural but was
measured to add, per participant, one UDP socket bound to 0.0.0.0 on top of the profile's
127.0.0.1 ones (rmw adds a transport of its own for that range); the profile alone already pings
127.0.0.1 only. Pure: reads and returns mappings, the caller applies them.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, MutableMapping
from pathlib import Path

PROFILES_ENV = "FASTRTPS_DEFAULT_PROFILES_FILE"
RANGE_ENV = "ROS_AUTOMATIC_DISCOVERY_RANGE"
DISCOVERY_SERVER_ENV = "ROS_DISCOVERY_SERVER"
LOOPBACK_PROFILE = Path(__file__).resolve().parent / "config" / "fastdds-loopback.xml"
# Any of these set (non-empty) means the user decided how DDS discovers: leave DDS alone.
USER_CHOICES = (
    PROFILES_ENV,
    "FASTDDS_DEFAULT_PROFILES_FILE",
    DISCOVERY_SERVER_ENV,
    RANGE_ENV,
    "ROS_STATIC_PEERS",
)


def loopback_defaults(environ: Mapping[str, str]) -> dict[str, str]:
    """Return the variables that confine DDS to loopback, or {} when the user chose already."""
    if any(environ.get(name, "").strip() for name in USER_CHOICES):
        return {}
    return {PROFILES_ENV: str(LOOPBACK_PROFILE), RANGE_ENV: "SYSTEM_DEFAULT"}


def confine_to_loopback(environ: MutableMapping[str, str] | None = None) -> dict[str, str]:
    """Apply `loopback_defaults` to `environ` (default: this process, hence its children too).

    Must run before the first DDS participant of the process exists. Returns what it set.
    """
    env = os.environ if environ is None else environ
    chosen = loopback_defaults(env)
    env.update(chosen)
    return chosen

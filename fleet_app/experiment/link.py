"""The emulated cloud link: a delay, a jitter and a loss per direction, as a pure delay line.

Kernel netem would do this, but this machine's kernel is built without it
(``CONFIG_NET_SCH_NETEM is not set``), so the experiment holds each packet in the kernel's
netfilter queue and releases it when `DelayLine` says (`emulator.py`). The model is the one
netem's: a one-way delay drawn per packet uniformly from ``[delay - jitter, delay + jitter]``,
independent loss, and, as netem does with jitter, no ordering enforced (a packet drawn a
short delay may overtake one drawn a long one). At the defaults no agent's own stream can
reorder: its frames are 20 ms apart (50 Hz) and delays differ by less than 20 ms.

Defaults: 20 ms +- 10 ms one way (10-30 ms), no loss: a regional cloud a few hundred km
away (the paper's testbed is Ericsson's real-time cloud in Sweden). Loss is off by default
because the experiment's pass criterion counts missed control cycles; set it to study loss.
"""

from __future__ import annotations

import random
from dataclasses import dataclass, field

DELAY_MAX_MS = 2000.0


class LinkProfileError(ValueError):
    """A link setting out of range; the message names the setting."""


@dataclass(frozen=True)
class Direction:
    """One direction of the link."""

    delay_ms: float = 20.0
    """mean one-way delay added [ms]"""
    jitter_ms: float = 10.0
    """half-width of the uniform spread around the delay [ms]"""
    loss: float = 0.0
    """fraction of packets dropped, 0..1"""

    def validate(self, name: str) -> None:
        """Raise LinkProfileError naming ``name`` and the first bad setting."""
        if not 0.0 <= self.delay_ms <= DELAY_MAX_MS:
            raise LinkProfileError(f"{name} delay: must be 0..{DELAY_MAX_MS:g} ms")
        if not 0.0 <= self.jitter_ms <= self.delay_ms:
            raise LinkProfileError(f"{name} jitter: must be 0..delay ({self.delay_ms:g} ms)")
        if not 0.0 <= self.loss <= 1.0:
            raise LinkProfileError(f"{name} loss: must be 0..1")


@dataclass(frozen=True)
class LinkProfile:
    """Both directions: uplink is robot -> cloud (odometry), downlink cloud -> robot."""

    uplink: Direction = field(default_factory=Direction)
    downlink: Direction = field(default_factory=Direction)

    def validate(self) -> None:
        """Raise LinkProfileError naming the first bad setting."""
        self.uplink.validate("uplink")
        self.downlink.validate("downlink")

    def as_dict(self) -> dict[str, dict[str, float]]:
        """Return the profile as JSON-ready data."""
        return {
            name: {"delay_ms": d.delay_ms, "jitter_ms": d.jitter_ms, "loss": d.loss}
            for name, d in (("uplink", self.uplink), ("downlink", self.downlink))
        }


DROP = None
"""What `DelayLine.admit` returns for a packet the link loses."""


@dataclass
class DelayLine:
    """When each packet of one direction leaves: delayed, sometimes lost."""

    direction: Direction
    rng: random.Random = field(default_factory=random.Random)
    admitted: int = 0
    dropped: int = 0

    def admit(self, arrival_ns: int) -> int | None:
        """Return the time [ns] the packet that arrived at ``arrival_ns`` leaves, or DROP."""
        if self.direction.loss and self.rng.random() < self.direction.loss:
            self.dropped += 1
            return DROP
        d = self.direction
        delay_ms = d.delay_ms + (self.rng.uniform(-d.jitter_ms, d.jitter_ms) if d.jitter_ms else 0)
        self.admitted += 1
        return arrival_ns + round(delay_ms * 1e6)

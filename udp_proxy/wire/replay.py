"""Sequence numbers: the sender's counter and the receiver's sliding replay window.

The window is the anti-replay scheme of IPsec (RFC 4303 Sec. 3.4.3, RFC 6479): the receiver
keeps the highest sequence accepted and a bitmap of the ``size`` sequences below it. A frame
above the highest is new and slides the window; one inside the window is accepted once (UDP
may reorder); one below it is too old to tell and is dropped. One window is kept per (agent,
frame type), because the proxy hears many agents and each agent sends several frame types.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from udp_proxy.wire.drops import DropReason
from udp_proxy.wire.frames import FrameType

DEFAULT_WINDOW = 1024
"""Sequences remembered below the highest: 20 s of odometry at 50 Hz, 100 s of commands."""

MAX_SEQUENCE = 2**64 - 1


def initial_sequence(now_ns: int) -> int:
    """Return a sender's first sequence number: the wall clock in microseconds.

    Starting from the clock instead of zero keeps sequences increasing across a restart of
    the sender, so the receiver's window does not reject a rebooted agent as a replay; a
    sender emits far fewer than one frame per microsecond, so the counter never overtakes it.
    """
    return max(0, now_ns // 1000) & MAX_SEQUENCE


@dataclass
class SequenceCounter:
    """A sender's monotonic sequence numbers, shared by every frame type it sends."""

    next_value: int

    def take(self) -> int:
        """Return the next sequence number and advance."""
        value = self.next_value
        self.next_value = (value + 1) & MAX_SEQUENCE
        return value


@dataclass
class _Window:
    highest: int
    seen: int  # bit k set: sequence (highest - k) was accepted


@dataclass
class ReplayWindow:
    """Per-(agent, frame type) sliding windows of accepted sequence numbers."""

    size: int = DEFAULT_WINDOW
    _windows: dict[tuple[int, FrameType], _Window] = field(default_factory=dict, repr=False)
    _mask: int = field(init=False, repr=False, default=0)

    def __post_init__(self) -> None:
        if self.size < 1:
            raise ValueError(f"replay window size must be at least 1, got {self.size}")
        self._mask = (1 << self.size) - 1

    def check(self, agent_id: int, kind: FrameType, sequence: int) -> DropReason | None:
        """Return why ``sequence`` would be refused, or None; changes nothing.

        A receiver checks every frame first and `commit`s only the frames it accepts after
        all its checks, so a frame dropped for any reason (a bad stamp, an agent out of
        range, a replay) leaves the window as it was and cannot lock the real sender out.
        """
        window = self._windows.get((agent_id, kind))
        if window is None or sequence > window.highest:
            return None
        offset = window.highest - sequence
        if offset >= self.size:
            return DropReason.TOO_OLD
        if window.seen >> offset & 1:
            return DropReason.REPLAYED
        return None

    def commit(self, agent_id: int, kind: FrameType, sequence: int) -> None:
        """Record ``sequence`` as seen; call only for a frame that passed `check` and every
        other check of the receiver (an unauthenticated or dropped frame must never move the
        window, or a forger could push it forward and lock the real sender out)."""
        window = self._windows.get((agent_id, kind))
        if window is None:
            self._windows[(agent_id, kind)] = _Window(highest=sequence, seen=1)
            return
        if sequence > window.highest:
            shift = sequence - window.highest
            window.seen = 1 if shift >= self.size else ((window.seen << shift) | 1)
            window.seen &= self._mask
            window.highest = sequence
            return
        offset = window.highest - sequence
        if offset < self.size:
            window.seen |= 1 << offset

    def accept(self, agent_id: int, kind: FrameType, sequence: int) -> DropReason | None:
        """`check`, then `commit` if it passed: for a receiver with no checks of its own."""
        refused = self.check(agent_id, kind, sequence)
        if refused is None:
            self.commit(agent_id, kind, sequence)
        return refused

    def highest(self) -> dict[tuple[int, FrameType], int]:
        """Return the highest accepted sequence of every (agent, frame type)."""
        return {key: window.highest for key, window in self._windows.items()}

    def refuse_up_to(self, agent_id: int, kind: FrameType, sequence: int) -> None:
        """Refuse every sequence up to ``sequence`` from now on (a restart's saved floor).

        The window becomes one that has seen ``sequence`` and all before it; a window that
        is already further along is left alone.
        """
        window = self._windows.get((agent_id, kind))
        if window is None or window.highest < sequence:
            self._windows[(agent_id, kind)] = _Window(highest=sequence, seen=self._mask)

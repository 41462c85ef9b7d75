"""Why a received frame was dropped, and how many were dropped for each reason."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from enum import StrEnum


class DropReason(StrEnum):
    """Every way `decode` refuses a frame, in the order it checks them."""

    WRONG_LENGTH = "wrong_length"
    BAD_MAGIC = "bad_magic"
    UNKNOWN_VERSION = "unknown_version"
    UNKNOWN_TYPE = "unknown_type"
    BAD_TAG = "bad_tag"
    NON_FINITE = "non_finite"
    MALFORMED = "malformed"
    OUT_OF_BOUNDS = "out_of_bounds"
    UNEXPECTED_TYPE = "unexpected_type"
    WRONG_AGENT = "wrong_agent"
    REPLAYED = "replayed"
    TOO_OLD = "too_old"


@dataclass
class DropCounters:
    """Dropped-frame counts, one field per `DropReason` (same names, so logs and tests agree)."""

    wrong_length: int = 0
    bad_magic: int = 0
    unknown_version: int = 0
    unknown_type: int = 0
    bad_tag: int = 0
    non_finite: int = 0
    malformed: int = 0
    out_of_bounds: int = 0
    unexpected_type: int = 0
    wrong_agent: int = 0
    replayed: int = 0
    too_old: int = 0

    def add(self, reason: DropReason) -> None:
        """Count one frame dropped for ``reason``."""
        setattr(self, reason.value, getattr(self, reason.value) + 1)

    def total(self) -> int:
        """Return the number of frames dropped for any reason."""
        return sum(self.as_dict().values())

    def as_dict(self) -> dict[str, int]:
        """Return the counts keyed by reason name."""
        return asdict(self)

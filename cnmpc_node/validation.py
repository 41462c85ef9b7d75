"""Checks on what enters the controller; a message that fails one is rejected and counted.

Each check returns None when the value is usable, else a short reason the node shell can use
as a counter label. A NaN that reached the solver would poison its warm start for every later
step, so nothing non-finite gets past these.
"""

from __future__ import annotations

from enum import StrEnum

import numpy as np
import numpy.typing as npt

from cnmpc_node.model import NX


class Rejection(StrEnum):
    """Why an input message was not used."""

    NON_FINITE = "non_finite"
    WRONG_SHAPE = "wrong_shape"
    UNKNOWN_AGENT = "unknown_agent"
    STALE = "stale"
    OUT_OF_BOUNDS = "out_of_bounds"
    """a measurement outside its documented range (e.g. a round trip above MAX_DELAY)"""


def check_vector(value: npt.ArrayLike, sizes: tuple[int, ...]) -> Rejection | None:
    """Reject a vector whose length is not in ``sizes`` or that holds NaN or inf."""
    array = np.asarray(value, dtype=float)
    if array.ndim != 1 or array.size not in sizes:
        return Rejection.WRONG_SHAPE
    if not np.all(np.isfinite(array)):
        return Rejection.NON_FINITE
    return None


def check_state(state: npt.ArrayLike) -> Rejection | None:
    """Check one agent's odometry state ``(p, v, roll, pitch)``."""
    return check_vector(state, (NX,))


def check_reference(reference: npt.ArrayLike) -> Rejection | None:
    """Check one agent's reference: a position (3) or a full state (8)."""
    return check_vector(reference, (3, NX))


def check_stamp(stamp: float, now: float, max_age: float) -> Rejection | None:
    """Reject a stamp that is not finite or older than ``max_age`` [s] at ``now``."""
    if not np.isfinite(stamp):
        return Rejection.NON_FINITE
    if now - stamp > max_age:
        return Rejection.STALE
    return None


def reference_state(reference: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Expand a position reference to a hover state (zero velocity and attitude)."""
    array = np.asarray(reference, dtype=float)
    state = np.zeros(NX)
    state[: array.size] = array
    return state

"""Delay compensation: predict the state at the time the next command will act.

The cloud controller sees a measurement taken ``d1`` ago and its command reaches the vehicle
``d2`` from now; ``tau = d1 + d2`` is the measured round trip. The solver must therefore
start from the state at ``now + d2``, reached from the measurement under the commands that
were already sent and will still act in between.

Paper Eq. 4-5 does this with one explicit Euler step of length ``tau`` on position and
velocity, driven by the single input ``u(t - tau)``, and leaves roll and pitch as measured.
This predictor instead

* integrates the full model of Eq. 3 (RK4, sub-steps no longer than ``dt``), so the
  attitude lag and the drag are part of the prediction and its error does not grow with
  ``tau^2`` the way one Euler step does;
* applies the actual queue of commands, each from the time it takes effect, so a delay of
  several control periods (several different inputs in flight) is handled;
* predicts roll and pitch as well, which the attitude-thrust model needs as a start.

With ``tau`` below the control period and a constant input it reduces to the paper's idea.

The work is bounded whatever the input: the prediction spans at most ``MAX_HORIZON``
(longer gaps start from ``act_at - MAX_HORIZON``), so one call takes at most
``MAX_HORIZON / dt`` RK4 steps plus one per queued command. A round trip above
``MAX_DELAY`` is not a delay to compensate but a link that is down, which the agents'
failsafe handles; the node refuses such link measurements (issue 13, F2).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from cnmpc_node.model import FloatArray, NumericModel

MAX_DELAY = 1.0
"""s: the largest round trip the controller compensates; link measurements above are refused."""
MAX_HORIZON = 2.0
"""s: the longest interval one prediction integrates (measurement age + downlink)."""


@dataclass(frozen=True)
class SentInput:
    """A command and the time [s] it takes effect on the vehicles (send time + downlink)."""

    apply_time: float
    inputs: FloatArray
    """(agents, 3) roll, pitch, thrust."""


def active_segments(
    queue: Sequence[SentInput], start: float, end: float, before: FloatArray
) -> list[tuple[float, float, FloatArray]]:
    """Split ``[start, end]`` into pieces with a constant input: (from, to, inputs).

    ``before`` is the input acting at ``start`` when no queued command is older than it.
    """
    ordered = sorted(queue, key=lambda sent: sent.apply_time)
    current = before
    for sent in ordered:
        if sent.apply_time <= start:
            current = sent.inputs
    segments: list[tuple[float, float, FloatArray]] = []
    t = start
    for sent in ordered:
        if start < sent.apply_time < end:
            segments.append((t, sent.apply_time, current))
            t, current = sent.apply_time, sent.inputs
    segments.append((t, end, current))
    return [seg for seg in segments if seg[1] > seg[0]]


class DelayPredictor:
    """Roll the model from a delayed measurement to the time the next command acts."""

    def __init__(self, model: NumericModel) -> None:
        self.model = model

    def predict(
        self,
        measured: FloatArray,
        measured_at: float,
        act_at: float,
        queue: Iterable[SentInput],
        before: FloatArray,
    ) -> FloatArray:
        """Return the states (agents, 8) at ``act_at`` from ``measured`` (at ``measured_at``).

        An interval longer than ``MAX_HORIZON`` is cut to its last ``MAX_HORIZON``, so no
        stamp or delay, however wrong, makes this loop for long.
        """
        x = np.array(measured, dtype=float)
        if not np.isfinite(measured_at) or not np.isfinite(act_at):
            return x
        measured_at = max(measured_at, act_at - MAX_HORIZON)
        for t0, t1, u in active_segments(list(queue), measured_at, act_at, before):
            x = self.model.advance(x, u, t1 - t0)
        return x

    def predict_round_trip(
        self,
        measured: FloatArray,
        tau: float,
        now: float,
        queue: Iterable[SentInput],
        before: FloatArray,
        uplink_share: float = 0.5,
    ) -> tuple[FloatArray, float]:
        """Predict over a measured round trip ``tau`` split into uplink and downlink.

        Returns the predicted states and the time the new command will act. Only the sum
        ``d1 + d2 = tau`` sets the prediction horizon; the split places the queued commands
        on the vehicle's time line.
        """
        tau = min(max(tau, 0.0), MAX_DELAY)
        act_at = now + (1.0 - uplink_share) * tau
        return self.predict(measured, act_at - tau, act_at, queue, before), act_at

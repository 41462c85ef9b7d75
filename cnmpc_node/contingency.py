"""The plan the agents fly, and what to send while a solve is late (pure, no I/O).

Every plan the controller sends was checked for the whole horizon and for all agents
together: each pair keeps its chords at ``R`` (rSafe plus the between-sample margin). The
solver asks its plans to end at rest, but that row is soft and plans far from their goals
end at up to about 1 m/s (measured), so the flown plan is the answer followed by its
*stopping tail*: a braking plan from the answer's last state, checked like the rest. While
no new answer is ready, sending that same extended plan's next inputs, one per period on
its own time grid, keeps every pair apart however long the solver stalls: every agent
follows the plan of the same solve, which is exactly the plan that was checked, and ends
at rest, where hover thrust keeps it.

This is the late-safe mode's fallback (:class:`cnmpc_node.controller.CnmpcController` with
``late_safe``): it costs an index into an array, so a shell can send it on time from its
control thread while the solve runs in another.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cnmpc_node.model import FloatArray, NumericModel, hover_input
from cnmpc_node.plan import Plan, shifted_plan

GRID_TOLERANCE = 0.25
"""Fraction of a period by which a tick may miss the plan's grid and still count as on it."""


@dataclass(frozen=True)
class FlownPlan:
    """A checked plan and the time [s] its first input acts on the vehicles."""

    plan: Plan
    acts_at: float
    sampling_time: float

    def index_at(self, time: float) -> int:
        """Return the plan stage whose input acts at ``time`` (past the end: the horizon)."""
        offset = (time - self.acts_at) / self.sampling_time
        return min(max(int(np.floor(offset + GRID_TOLERANCE)), 0), self.plan.horizon)

    def input_at(self, time: float, model: NumericModel) -> FloatArray:
        """Return the inputs (agents, 3) the plan applies at ``time``; hover past its end."""
        stage = self.index_at(time)
        if stage >= self.plan.horizon:
            return np.tile(hover_input(model.params), (self.plan.agents, 1))
        return np.asarray(self.plan.inputs[stage], dtype=float).copy()

    def rest(self, model: NumericModel, x0: FloatArray, time: float) -> Plan:
        """Return what is left of the plan from ``time`` (hover after its end), rolled out
        from ``x0``: what the agents fly from there if no new answer comes."""
        return shifted_plan(model, self.plan, x0, self.index_at(time))

    def continued(self, model: NumericModel, x0: FloatArray, time: float, horizon: int) -> Plan:
        """Return the rest of the plan from ``time``, rolled out again from ``x0``.

        It is the warm start of the next solve and the first candidate of its fallback
        (continuing the plan the agents fly needs no new command at all), so it keeps the
        length of a solver's plan, ``horizon``.
        """
        rest = self.rest(model, x0, time)
        return Plan(rest.states[: horizon + 1], rest.inputs[:horizon])


def with_stop(plan: Plan, tail: Plan) -> Plan:
    """Return ``plan`` followed by ``tail``, a plan that starts at ``plan``'s last state."""
    states = np.concatenate([plan.states, tail.states[1:]], axis=0)
    return Plan(states, np.concatenate([plan.inputs, tail.inputs], axis=0))

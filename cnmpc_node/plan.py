"""Plans, their shift from one control step to the next, and cold-start guesses.

A plan is what a solve produces and what the next solve starts from: the predicted states
of every agent over the horizon and the inputs that produce them. The guesses matter more
than they look: the notes measured 11-44 s for a first solve from a naive guess at 10+
agents, and a shifted plan makes every later solve a small correction.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cnmpc_fleet.spec.model import GRAVITY
from cnmpc_node.model import NU, NX, POSITION, VELOCITY, FloatArray, NumericModel, hover_input


@dataclass(frozen=True)
class Plan:
    """States (N+1, agents, 8), ``states[0]`` the initial state, and inputs (N, agents, 3)."""

    states: FloatArray
    inputs: FloatArray

    @property
    def horizon(self) -> int:
        return int(self.inputs.shape[0])

    @property
    def agents(self) -> int:
        return int(self.inputs.shape[1])


@dataclass(frozen=True)
class BackendResult:
    """What an optimisation backend returns before the deadline and fallback logic."""

    plan: Plan | None
    iterations: int
    status: str
    success: bool


def rollout_plan(model: NumericModel, x0: FloatArray, inputs: FloatArray) -> Plan:
    """Return the plan the model follows from ``x0`` under ``inputs``."""
    return Plan(model.rollout(x0, inputs), inputs)


def shift_inputs(inputs: FloatArray, tail: FloatArray, steps: int = 1) -> FloatArray:
    """Drop the first ``steps`` inputs and append ``tail`` (agents, 3) to keep the horizon."""
    steps = min(max(steps, 0), inputs.shape[0])
    appended = np.broadcast_to(tail, (steps, *inputs.shape[1:]))
    return np.concatenate([inputs[steps:], appended], axis=0)


def shifted_plan(model: NumericModel, plan: Plan, x0: FloatArray, steps: int = 1) -> Plan:
    """Shift a plan by ``steps`` samples and roll it out again from the measured ``x0``.

    Rolling out from the measurement (instead of reusing the old predicted states) keeps the
    guess dynamically consistent whatever the plant did in between. The appended inputs are
    hover: the corridor SQP's plans end at rest, where hover keeps them, so the appended
    interval is as safe as the plan's last state.
    """
    hover = np.tile(hover_input(model.params), (plan.agents, 1))
    return rollout_plan(model, x0, shift_inputs(plan.inputs, hover, steps))


def hover_guess(model: NumericModel, x0: FloatArray, N: int) -> Plan:
    """Guess hover thrust with level attitude for every agent (the safest cold start)."""
    inputs = np.broadcast_to(hover_input(model.params), (N, x0.shape[0], NU)).copy()
    return rollout_plan(model, x0, inputs)


def line_guess(x0: FloatArray, goals: FloatArray, N: int, dt: float, speed: float) -> Plan:
    """Guess straight lines at ``speed`` [m/s] towards the goal positions, hover inputs.

    The states are not dynamically consistent; multiple-shooting solvers accept that and it
    points them at the goals from the first iteration. It respects no collision constraint.
    """
    agents = x0.shape[0]
    offset = goals - x0[:, POSITION]
    distance = np.linalg.norm(offset, axis=1, keepdims=True)
    direction = np.divide(offset, distance, out=np.zeros_like(offset), where=distance > 1e-9)
    t = dt * np.arange(N + 1)[:, None, None]
    travel = np.minimum(speed * t, distance[None])
    states = np.zeros((N + 1, agents, NX))
    states[:, :, POSITION] = x0[None, :, POSITION] + travel * direction[None]
    moving = (speed * t < distance[None]).astype(float)
    states[:, :, VELOCITY] = speed * moving * direction[None]
    states[0] = x0
    inputs = np.zeros((N, agents, NU))
    inputs[..., 2] = GRAVITY
    return Plan(states, inputs)


BRAKE_TIME = 0.25
"""Time constant [s] of the braking fallback: it asks for ``-v / BRAKE_TIME``."""


def brake_plan(
    model: NumericModel,
    x0: FloatArray,
    N: int,
    lower: FloatArray,
    upper: FloatArray,
    roll_gain: float,
    pitch_gain: float,
) -> Plan:
    """Return a plan that brings every agent to rest where it is, as fast as the bounds let.

    A velocity loop on the model: ask for ``-v / BRAKE_TIME``, tilt by the small-angle
    inverse of Eq. 3 (``a_x = T sin(pitch)``, ``a_y = -T sin(roll)``) and set the thrust for
    the vertical part, clipped to the input bounds. It is the fallback's second candidate
    when the shifted plan no longer clears every pair (a disturbance, a late command).
    """
    g = model.params.gravity
    states = [x0]
    inputs = []
    x = x0
    for _ in range(N):
        want = -x[:, 3:6] / BRAKE_TIME
        thrust = (g + want[:, 2]) / np.maximum(np.cos(x[:, 6]) * np.cos(x[:, 7]), 0.5)
        pitch = np.arcsin(np.clip(want[:, 0] / np.maximum(thrust, 1e-3), -0.9, 0.9))
        roll = np.arcsin(np.clip(-want[:, 1] / np.maximum(thrust, 1e-3), -0.9, 0.9))
        u = np.stack([roll / roll_gain, pitch / pitch_gain, thrust], axis=1)
        u = np.clip(u, lower, upper)
        x = model.step(x, u)
        inputs.append(u)
        states.append(x)
    return Plan(np.stack(states), np.stack(inputs))

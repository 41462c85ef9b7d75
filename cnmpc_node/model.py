"""UAV prediction model of the CNMPC (paper Eq. 3): continuous dynamics and RK4 step.

Per agent the state is ``x = (px, py, pz, vx, vy, vz, roll, pitch)`` and the input is
``u = (roll_cmd, pitch_cmd, thrust)``. Yaw is not modelled: the controller works in a frame
with yaw 0 and the commanded yaw rate is passed through to the vehicle untouched. The thrust
is mass-normalised (m/s^2), so the paper's ``F/m`` is the input itself.

Units: positions [m], velocities [m/s], angles [rad], thrust [m/s^2], time [s].
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
import numpy.typing as npt

from cnmpc_fleet.spec.model import GRAVITY, NmpcSpec
from cnmpc_node import native
from cnmpc_node.casadi_buffer import BufferedFunction

NX = 8
"""States per agent: position (3), velocity (3), roll, pitch."""
NU = 3
"""Inputs per agent: roll command, pitch command, mass-normalised thrust."""
POSITION = slice(0, 3)
VELOCITY = slice(3, 6)
ATTITUDE = slice(6, 8)

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class ModelParameters:
    """The numbers of Eq. 3 in the form the dynamics use them."""

    roll_gain: float
    roll_time_constant: float
    pitch_gain: float
    pitch_time_constant: float
    drag: tuple[float, float, float]
    gravity: float = GRAVITY

    @classmethod
    def from_spec(cls, spec: NmpcSpec) -> ModelParameters:
        """Read the attitude gains, time constants and drag of an :class:`NmpcSpec`."""
        m = spec.model
        drag = (float(m.drag[0]), float(m.drag[1]), float(m.drag[2]))
        return cls(m.roll_gain, m.roll_time_constant, m.pitch_gain, m.pitch_time_constant, drag)


def hover_input(params: ModelParameters) -> FloatArray:
    """Return the input that holds an agent still: level attitude, thrust equal to g."""
    return np.array([0.0, 0.0, params.gravity])


def continuous_dynamics(x: ca.SX, u: ca.SX, params: ModelParameters) -> ca.SX:
    """Return dx/dt of one agent (Eq. 3) as a CasADi expression.

    The body z axis in the yaw-0 frame is R(roll, pitch) e3 = (sin(pitch) cos(roll),
    -sin(roll), cos(pitch) cos(roll)) for the ZYX Euler convention.
    """
    v = x[VELOCITY]
    roll, pitch = x[6], x[7]
    roll_cmd, pitch_cmd, thrust = u[0], u[1], u[2]
    body_z = ca.vertcat(ca.sin(pitch) * ca.cos(roll), -ca.sin(roll), ca.cos(pitch) * ca.cos(roll))
    drag = ca.DM(params.drag)
    a = thrust * body_z - ca.vertcat(0, 0, params.gravity) - drag * v  # m/s^2
    roll_rate = (params.roll_gain * roll_cmd - roll) / params.roll_time_constant  # rad/s
    pitch_rate = (params.pitch_gain * pitch_cmd - pitch) / params.pitch_time_constant  # rad/s
    return ca.vertcat(v, a, roll_rate, pitch_rate)


def _rk4(x: ca.SX, u: ca.SX, h: ca.SX | float, params: ModelParameters) -> ca.SX:
    k1 = continuous_dynamics(x, u, params)
    k2 = continuous_dynamics(x + h / 2 * k1, u, params)
    k3 = continuous_dynamics(x + h / 2 * k2, u, params)
    k4 = continuous_dynamics(x + h * k3, u, params)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def rk4_step(params: ModelParameters, dt: float) -> ca.Function:
    """Build ``F(x, u) -> x_next``: one classic RK4 step of length ``dt`` for one agent.

    The input is held constant over the step (zero-order hold), as the vehicle holds the
    last command until the next one arrives.
    """
    x = ca.SX.sym("x", NX)
    u = ca.SX.sym("u", NU)
    return ca.Function("F", [x, u], [_rk4(x, u, dt, params)], ["x", "u"], ["x_next"])


def rk4_variable_step(params: ModelParameters) -> ca.Function:
    """Build ``F(x, u, h) -> x_next`` with the step length ``h`` [s] as an input."""
    x = ca.SX.sym("x", NX)
    u = ca.SX.sym("u", NU)
    h = ca.SX.sym("h")
    return ca.Function("F_h", [x, u, h], [_rk4(x, u, h, params)], ["x", "u", "h"], ["x_next"])


class NumericModel:
    """Evaluate the discrete model on numpy arrays of many agents at once.

    Used by the predictor, the initial guesses, the safety check and the test plant; the
    CasADi function is mapped over agents so one call advances the whole swarm.
    """

    def __init__(self, params: ModelParameters, dt: float) -> None:
        self.params = params
        self.dt = dt
        self._step = rk4_step(params, dt)
        self._variable = rk4_variable_step(params)
        self._mapped: dict[int, ca.Function] = {}
        self._mapped_variable: dict[int, ca.Function] = {}
        self._rollouts: dict[tuple[int, int], BufferedFunction] = {}

    def step(self, x: FloatArray, u: FloatArray) -> FloatArray:
        """Advance states ``x`` (agents, 8) under inputs ``u`` (agents, 3) by one step."""
        agents = x.shape[0]
        if agents not in self._mapped:
            self._mapped[agents] = self._step.map(agents)
        x_next = self._mapped[agents](x.T, u.T)
        return np.asarray(x_next, dtype=float).T.reshape(agents, NX)

    def advance(self, x: FloatArray, u: FloatArray, duration: float) -> FloatArray:
        """Advance states (agents, 8) under constant inputs (agents, 3) for ``duration`` [s].

        The interval is cut into equal RK4 steps no longer than the model's ``dt``.
        """
        if duration <= 0.0:
            return x.copy()
        agents = x.shape[0]
        if agents not in self._mapped_variable:
            self._mapped_variable[agents] = self._variable.map(agents)
        steps = max(1, int(np.ceil(duration / self.dt - 1e-9)))
        h = duration / steps
        for _ in range(steps):
            x = np.asarray(self._mapped_variable[agents](x.T, u.T, h), dtype=float).T
        return x.reshape(agents, NX)

    def horizon_rollout(self, steps: int) -> ca.Function:
        """Return one agent's ``steps``-step rollout ``(x0, U) -> X`` (8 x steps), which
        :meth:`rollout` evaluates compiled when ``make build-native`` built it
        (:mod:`cnmpc_node.native`)."""
        accumulated = self._step.mapaccum(steps)
        x0, U = accumulated.mx_in(0), accumulated.mx_in(1)
        return ca.Function(f"rollout_{steps}", [x0, U], accumulated.call([x0, U]))

    def rollout(self, x0: FloatArray, inputs: FloatArray) -> FloatArray:
        """Return the states (steps+1, agents, 8) reached from ``x0`` under ``inputs``.

        ``inputs`` has shape (steps, agents, 3); one call evaluates the whole horizon.
        """
        steps, agents = inputs.shape[0], x0.shape[0]
        if (steps, agents) not in self._rollouts:
            accumulated = native.load(self.horizon_rollout(steps)).map(agents)
            self._rollouts[(steps, agents)] = BufferedFunction(accumulated)
        (X,) = self._rollouts[(steps, agents)](x0.ravel(), inputs.transpose(1, 0, 2).ravel())
        states = X.reshape(agents, steps, NX).transpose(1, 0, 2)
        return np.concatenate([x0[None], states])

"""Adaptive scheduling (beyond the paper): CPU follows each CNMPC's measured solve times. Pure.

Once a second the operator feeds every controller's latest solve-time p95 (from its
``/fleet/controller_status``) to `AdaptivePolicy.decide`. With ``Ts`` the sampling time:

* a controller whose p95 stayed above ``threshold * Ts`` for ``window`` seconds is
  *overloaded*: its CPU request and limit are raised by ``cpuStep`` if its node has that much
  unrequested CPU and the limit stays within ``cpuCap``; otherwise the effective agentMax is
  lowered below that controller's agent count, so the fleet is re-partitioned into more,
  smaller controllers (make-before-break, as for any re-partition);
* a raised controller whose p95 stayed below ``release * Ts`` for ``releaseWindow`` seconds
  gives ``cpuStep`` back; once every controller has been idle that long, a lowered agentMax
  goes back up by one.

Hysteresis comes from the two thresholds, the two windows (short to act, long to give back)
and from restarting a controller's window after each decision: nothing flaps faster than
``window``. Only samples of a controller's current generation count (during a handover the
replaced pod still publishes), and a sample older than `STALE_AFTER` is ignored.

The state the decisions leave (`AdaptiveState`) lives in the Fleet's ``status.adaptive``,
so it survives an operator restart; the windows are in memory and simply start again.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

from cnmpc_fleet.spec.model import FleetSpec
from fleet_operator.plan import FleetPlan
from fleet_operator.resources import ControllerResources, Quantities

STALE_AFTER = 3.0
"""Seconds after which a controller's last sample no longer counts."""
DECISIONS_KEPT = 10
"""How many recent decisions ``status.adaptive.decisions`` keeps."""
RESIZE, ROLLOUT = "resize", "rollout"
"""How a raise reaches the pods: in place (the pods' ``resize`` subresource, Kubernetes
>= 1.33), or through the Deployment's template (a rolling update) where that is refused."""


@dataclass(frozen=True)
class Sample:
    """One controller status: its solve-time p95 [s] at a time [s] on the operator's clock."""

    controller: str
    generation: int
    p95: float
    time: float


@dataclass(frozen=True)
class Decision:
    """One adaptive action, as reported in status, condition and event."""

    time: float
    kind: str
    """``RaiseCpu``, ``LowerAgentMax``, ``ReleaseCpu`` or ``RestoreAgentMax``"""
    controller: str
    message: str

    def as_dict(self) -> dict[str, Any]:
        """Return the decision as JSON-ready data."""
        return {
            "time": round(self.time, 3),
            "kind": self.kind,
            "controller": self.controller,
            "message": self.message,
        }


@dataclass(frozen=True)
class AdaptiveState:
    """What the decisions changed: extra CPU per controller and the effective agentMax."""

    boosts: Mapping[str, int] = field(default_factory=dict)
    """millicores added to a controller's request and limit"""
    agent_max: int | None = None
    """the effective agentMax (None: the spec's)"""
    decisions: tuple[Decision, ...] = ()
    mode: str = RESIZE

    def as_status(self) -> dict[str, Any]:
        """Return the ``status.adaptive`` block."""
        return {
            "mode": self.mode,
            "agentMax": self.agent_max,
            "cpuBoostMillicores": dict(sorted(self.boosts.items())),
            "decisions": [d.as_dict() for d in self.decisions],
        }

    @classmethod
    def from_status(cls, status: Mapping[str, Any] | None) -> AdaptiveState:
        """Read ``status.adaptive`` back; anything malformed counts as no adaptation."""
        block = (status or {}).get("adaptive")
        if not isinstance(block, Mapping):
            return cls()
        try:
            boosts = {str(k): int(v) for k, v in (block.get("cpuBoostMillicores") or {}).items()}
            agent_max = block.get("agentMax")
            decisions = tuple(
                Decision(float(d["time"]), str(d["kind"]), str(d["controller"]), str(d["message"]))
                for d in block.get("decisions") or []
            )
            mode = ROLLOUT if block.get("mode") == ROLLOUT else RESIZE
            return cls(
                {k: v for k, v in boosts.items() if v > 0},
                None if agent_max is None else max(int(agent_max), 1),
                decisions,
                mode,
            )
        except (TypeError, ValueError, KeyError, AttributeError):
            return cls()


@dataclass(frozen=True)
class ControllerView:
    """What the policy needs to know of one planned controller."""

    generation: int
    agents: int
    limit_millicores: int
    """its CPU limit as planned by the resource model, without the boost"""
    node_room_millicores: int | None
    """unrequested CPU on its node (None: not scheduled yet, no raise possible)"""


@dataclass
class _Window:
    over_since: float | None = None
    idle_since: float | None = None
    last: Sample | None = None


class AdaptivePolicy:
    """The hysteresis windows of every controller, and the decisions they lead to."""

    def __init__(self) -> None:
        self._windows: dict[str, _Window] = {}
        self._last_action: float | None = None

    def observe(self, sample: Sample, threshold_s: float, release_s: float) -> None:
        """Take one status sample; ``threshold_s``/``release_s`` are the limits in seconds."""
        window = self._windows.setdefault(sample.controller, _Window())
        if window.last is not None and window.last.generation != sample.generation:
            window.over_since = window.idle_since = None
        window.last = sample
        finite = math.isfinite(sample.p95)
        if finite and sample.p95 > threshold_s:
            window.over_since = sample.time if window.over_since is None else window.over_since
        else:
            window.over_since = None
        if finite and sample.p95 < release_s:
            window.idle_since = sample.time if window.idle_since is None else window.idle_since
        else:
            window.idle_since = None

    def decide(
        self,
        spec: FleetSpec,
        state: AdaptiveState,
        controllers: Mapping[str, ControllerView],
        now: float,
    ) -> tuple[AdaptiveState, list[Decision]]:
        """Return the new state and what was decided at ``now`` (at most one action)."""
        config = spec.adaptive
        boosts = {name: v for name, v in state.boosts.items() if name in controllers and v > 0}
        state = replace(state, boosts=boosts)
        if not config.enabled:
            if state.boosts or state.agent_max is not None:
                return AdaptiveState(decisions=state.decisions, mode=state.mode), []
            return state, []
        if self._last_action is not None and now - self._last_action < config.window:
            return state, []
        step = round(config.cpu_step * 1000)
        cap = round(spec.resources.cpu_cap * 1000)
        effective = spec.agent_max if state.agent_max is None else state.agent_max
        fresh = {
            name: window
            for name, window in self._windows.items()
            if name in controllers
            and window.last is not None
            and window.last.generation == controllers[name].generation
            and now - window.last.time <= STALE_AFTER
        }
        for name, window in sorted(fresh.items()):
            if window.over_since is None or now - window.over_since < config.window:
                continue
            view = controllers[name]
            assert window.last is not None
            p95_ms = window.last.p95 * 1e3
            boosted = view.limit_millicores + boosts.get(name, 0) + step
            room = view.node_room_millicores
            if room is not None and room >= step and boosted <= cap:
                boosts[name] = boosts.get(name, 0) + step
                decision = Decision(
                    now,
                    "RaiseCpu",
                    name,
                    f"solve p95 {p95_ms:.1f} ms over {config.threshold:g} x samplingTime for "
                    f"{config.window:g} s: CPU limit {boosted - step}m -> {boosted}m",
                )
            elif view.agents > 1 and effective > 1:
                lowered = min(effective, view.agents) - 1
                decision = Decision(
                    now,
                    "LowerAgentMax",
                    name,
                    f"solve p95 {p95_ms:.1f} ms over {config.threshold:g} x samplingTime and "
                    f"no room for {step}m more on its node: agentMax {effective} -> {lowered}",
                )
                return self._acted(state, boosts, lowered, decision, name)
            else:
                continue
            return self._acted(state, boosts, state.agent_max, decision, name)
        idle_long = {
            name
            for name, window in fresh.items()
            if window.idle_since is not None and now - window.idle_since >= config.release_window
        }
        for name in sorted(idle_long & set(boosts)):
            boosts[name] = max(boosts[name] - step, 0)
            if not boosts[name]:
                del boosts[name]
            decision = Decision(
                now,
                "ReleaseCpu",
                name,
                f"solve p95 under {config.release:g} x samplingTime for "
                f"{config.release_window:g} s: {step}m given back",
            )
            return self._acted(state, boosts, state.agent_max, decision, name)
        if state.agent_max is not None and idle_long and idle_long == set(controllers):
            restored = state.agent_max + 1
            decision = Decision(
                now,
                "RestoreAgentMax",
                "",
                f"every controller idle for {config.release_window:g} s: agentMax "
                f"{state.agent_max} -> {restored}",
            )
            agent_max = None if restored >= spec.agent_max else restored
            return self._acted(state, boosts, agent_max, decision, None)
        return state, []

    def _acted(
        self,
        state: AdaptiveState,
        boosts: dict[str, int],
        agent_max: int | None,
        decision: Decision,
        controller: str | None,
    ) -> tuple[AdaptiveState, list[Decision]]:
        self._last_action = decision.time
        for name, window in self._windows.items():
            if controller is None or name == controller:
                window.over_since = window.idle_since = None
        decisions = (*state.decisions, decision)[-DECISIONS_KEPT:]
        return AdaptiveState(boosts, agent_max, decisions, state.mode), [decision]


def effective_spec(spec: FleetSpec, state: AdaptiveState) -> FleetSpec:
    """Return the spec the plan is made from: the adaptive agentMax in place of the spec's."""
    if not spec.adaptive.enabled or state.agent_max is None:
        return spec
    return replace(spec, agent_max=min(state.agent_max, spec.agent_max))


def adapted_condition_fields(state: AdaptiveState) -> tuple[bool, str, str]:
    """Return (status, reason, message) of the ``Adapted`` condition."""
    if not state.boosts and state.agent_max is None:
        return False, "AsPlanned", "every controller runs with the resource model's CPU"
    last = state.decisions[-1] if state.decisions else None
    reason = last.kind if last else "Adapted"
    parts = [f"{name} +{milli}m" for name, milli in sorted(state.boosts.items())]
    if state.agent_max is not None:
        parts.append(f"agentMax {state.agent_max}")
    return True, reason, "; ".join(parts)


def boosted_plan(plan: FleetPlan, boosts: Mapping[str, int], cap_millicores: int) -> FleetPlan:
    """Return ``plan`` with each boost added to its controller's CPU request and limit."""

    def boosted(resources: ControllerResources, extra: int) -> ControllerResources:
        def add(q: Quantities) -> Quantities:
            return Quantities(min(q.millicores + extra, cap_millicores), q.mebibytes)

        return ControllerResources(add(resources.requests), add(resources.limits))

    return replace(
        plan,
        controllers=tuple(
            replace(c, resources=boosted(c.resources, boosts[c.name])) if boosts.get(c.name) else c
            for c in plan.controllers
        ),
    )

"""The Fleet spec: the one source of truth for every setting of the system.

The CRD schema (`deploy/crds/`), the CLI flags and defaults, and the Helm values are all
generated from these dataclasses. Every field carries its unit and bounds; the defaults are
chosen for a Crazyflie-class quadrotor flown at 10 Hz (see docs/architecture.md).
"""

from __future__ import annotations

from dataclasses import dataclass

from cnmpc_fleet.spec.fields import CrossFieldRule, spec_field

GRAVITY = 9.81
"""Standard gravity [m/s^2], the mass-normalised hover thrust."""


@dataclass(frozen=True)
class Weights:
    """Diagonal NMPC cost weights (paper Eq. 6)."""

    state: tuple[float, ...] = spec_field(
        (4.0, 4.0, 6.0, 1.0, 1.0, 1.0, 0.2, 0.2),
        "Qx: state-error weights for (px, py, pz, vx, vy, vz, roll, pitch)",
        min_items=8,
        max_items=8,
        item_minimum=0.0,
        json_name="Qx",
    )
    input_rate: tuple[float, ...] = spec_field(
        (5.0, 5.0, 1.0),
        "Qdu: input-rate weights for (roll, pitch, thrust), including the step from the "
        "last applied input",
        min_items=3,
        max_items=3,
        item_minimum=0.0,
        json_name="Qdu",
    )
    input_hover: tuple[float, ...] = spec_field(
        (2.0, 2.0, 0.5),
        "Qu: weights on the input's deviation from hover for (roll, pitch, thrust)",
        min_items=3,
        max_items=3,
        item_minimum=0.0,
        json_name="Qu",
    )


@dataclass(frozen=True)
class InputBounds:
    """Box bounds on each agent's attitude-thrust command (paper Eq. 8c)."""

    roll_max: float = spec_field(
        0.4,
        "Largest commanded roll magnitude",
        unit="rad",
        minimum=0.0,
        exclusive_minimum=True,
        maximum=1.2,
    )
    pitch_max: float = spec_field(
        0.4,
        "Largest commanded pitch magnitude",
        unit="rad",
        minimum=0.0,
        exclusive_minimum=True,
        maximum=1.2,
    )
    yaw_rate_max: float = spec_field(
        1.0,
        "Largest commanded yaw-rate magnitude",
        unit="rad/s",
        minimum=0.0,
        maximum=10.0,
    )
    thrust_min: float = spec_field(
        4.0,
        "Smallest mass-normalised thrust",
        unit="m/s^2",
        minimum=0.0,
        maximum=GRAVITY,
    )
    thrust_max: float = spec_field(
        16.0,
        "Largest mass-normalised thrust",
        unit="m/s^2",
        minimum=GRAVITY,
        maximum=60.0,
    )


@dataclass(frozen=True)
class AttitudeModel:
    """First-order attitude response and drag of the prediction model (paper Eq. 3)."""

    roll_gain: float = spec_field(
        1.0,
        "K_phi: steady-state gain from commanded to actual roll",
        minimum=0.1,
        maximum=5.0,
    )
    roll_time_constant: float = spec_field(
        0.15,
        "alpha_phi: roll time constant",
        unit="s",
        minimum=0.01,
        maximum=2.0,
    )
    pitch_gain: float = spec_field(
        1.0,
        "K_theta: steady-state gain from commanded to actual pitch",
        minimum=0.1,
        maximum=5.0,
    )
    pitch_time_constant: float = spec_field(
        0.15,
        "alpha_theta: pitch time constant",
        unit="s",
        minimum=0.01,
        maximum=2.0,
    )
    drag: tuple[float, ...] = spec_field(
        (0.1, 0.1, 0.2),
        "A: linear drag coefficients (x, y, z)",
        unit="1/s",
        min_items=3,
        max_items=3,
        item_minimum=0.0,
    )


@dataclass(frozen=True)
class NmpcSpec:
    """Arguments of every CNMPC (the paper's CNMPC^args)."""

    horizon: int = spec_field(20, "Prediction horizon", unit="steps", minimum=1, maximum=200)
    sampling_time: float = spec_field(
        0.1,
        "Controller period and model discretisation step",
        unit="s",
        minimum=0.01,
        maximum=1.0,
    )
    r_safe: float = spec_field(
        0.8,
        "Minimum centre-to-centre distance between any two agents",
        unit="m",
        minimum=0.0,
        maximum=20.0,
        json_name="rSafe",
    )
    weights: Weights = spec_field(Weights(), "Cost weights (paper Eq. 6)")
    input_bounds: InputBounds = spec_field(InputBounds(), "Input bounds (paper Eq. 8c)")
    model: AttitudeModel = spec_field(AttitudeModel(), "Prediction-model parameters")
    solver: str = spec_field(
        "sqp-corridor",
        "Optimisation method used by every CNMPC",
        enum=("ipopt", "ipopt-tuned", "sqp-corridor"),
    )
    max_iterations: int = spec_field(
        100,
        "Iteration cap of one solve",
        unit="iterations",
        minimum=1,
        maximum=10000,
    )
    time_budget: float = spec_field(
        0.08,
        "Deadline of one solve; on a miss the safe fallback is published",
        unit="s",
        minimum=0.001,
        maximum=1.0,
    )


@dataclass(frozen=True)
class ResourceModel:
    """Parameters of the paper's resource formulas (Eq. 1-2) and their bounds."""

    cpu_per_agent: float = spec_field(
        0.05,
        "a (paper): CPU added per extra agent, before the 1/(1-N) scaling",
        unit="cores",
        minimum=0.0,
        maximum=64.0,
    )
    mem_per_agent: float = spec_field(
        16.0,
        "b (paper): memory added per extra agent, before the 1/(1-N) scaling",
        unit="MiB",
        minimum=0.0,
        maximum=65536.0,
    )
    horizon_factor: float = spec_field(
        0.5,
        "N (paper): load factor of the NMPC horizon and rate, 0 <= N < 1",
        minimum=0.0,
        maximum=1.0,
        exclusive_maximum=True,
    )
    cpu_min: float = spec_field(
        0.25,
        "CPU^n_min: request of a one-agent CNMPC",
        unit="cores",
        minimum=0.001,
        maximum=256.0,
    )
    cpu_max: float = spec_field(
        1.0,
        "CPU^n_max: limit of a one-agent CNMPC",
        unit="cores",
        minimum=0.001,
        maximum=256.0,
    )
    mem_min: float = spec_field(
        128.0,
        "M^n_min: memory request of a one-agent CNMPC",
        unit="MiB",
        minimum=1.0,
        maximum=1048576.0,
    )
    mem_max: float = spec_field(
        256.0,
        "M^n_max: memory limit of a one-agent CNMPC",
        unit="MiB",
        minimum=1.0,
        maximum=1048576.0,
    )
    cpu_cap: float = spec_field(
        16.0,
        "Ceiling on any CNMPC's CPU request and limit",
        unit="cores",
        minimum=0.001,
        maximum=1024.0,
    )
    mem_cap: float = spec_field(
        32768.0,
        "Ceiling on any CNMPC's memory request and limit",
        unit="MiB",
        minimum=1.0,
        maximum=4194304.0,
    )


@dataclass(frozen=True)
class FailsafeSpec:
    """Onboard failsafe timings of every agent (enforced on the robot, not in the cloud)."""

    hold_after: float = spec_field(
        0.5,
        "Hold position when no valid command arrived for this long",
        unit="s",
        minimum=0.05,
        maximum=60.0,
    )
    land_after: float = spec_field(
        3.0,
        "Descend and land when no valid command arrived for this long",
        unit="s",
        minimum=0.1,
        maximum=600.0,
    )
    descent_rate: float = spec_field(
        0.5,
        "Vertical speed of a failsafe landing",
        unit="m/s",
        minimum=0.05,
        maximum=5.0,
    )
    max_command_age: float = spec_field(
        0.3,
        "A command answering odometry older than this is not valid (a dead uplink holds too)",
        unit="s",
        minimum=0.02,
        maximum=60.0,
    )


@dataclass(frozen=True)
class AdaptiveSpec:
    """Beyond the paper: the operator adapts each CNMPC's CPU to its measured solve times."""

    enabled: bool = spec_field(
        False,
        "Adapt each CNMPC's CPU (or agentMax) to its measured solve-time p95",
    )
    threshold: float = spec_field(
        0.6,
        "Solve-time p95 above this fraction of samplingTime counts as overloaded",
        minimum=0.05,
        maximum=1.0,
    )
    release: float = spec_field(
        0.25,
        "Solve-time p95 below this fraction of samplingTime counts as idle",
        minimum=0.0,
        maximum=1.0,
    )
    window: float = spec_field(
        3.0,
        "Seconds overloaded before the operator acts, and between two of its actions",
        unit="s",
        minimum=1.0,
        maximum=600.0,
    )
    release_window: float = spec_field(
        30.0,
        "Seconds idle before a raise is given back",
        unit="s",
        minimum=1.0,
        maximum=3600.0,
    )
    cpu_step: float = spec_field(
        0.5,
        "CPU added to an overloaded CNMPC's limit (and request) per decision",
        unit="cores",
        minimum=0.05,
        maximum=64.0,
    )


_LABEL_PAIR = r"[^=,\s]+=[^=,\s]*"
NODE_SELECTOR_PATTERN = rf"^$|^{_LABEL_PAIR}(,{_LABEL_PAIR})*$"
DISCOVERY_PATTERN = r"^(service|loopback|[A-Za-z0-9][A-Za-z0-9.-]*:[1-9][0-9]{0,4})$"
"""``service``, ``loopback`` or a discovery server's HOST:PORT (an IPv4 address or DNS name)."""


@dataclass(frozen=True)
class PodSpec:
    """How the CNMPC pods run: their network, probe port and nodes (docs/architecture.md)."""

    network: str = spec_field(
        "host",
        "host: the node's network, probes of cnmpc-k on httpPort + 2k (+1); pod: a CNI network",
        enum=("host", "pod"),
    )
    http_port: int = spec_field(
        18000,
        "Base TCP port of the CNMPC probes and metrics",
        unit="port",
        minimum=1024,
        maximum=60000,
    )
    node_selector: str = spec_field(
        "",
        "Nodes for the pods, label=value[,...], also tolerated as NoSchedule taints; empty: any",
        pattern=NODE_SELECTOR_PATTERN,
    )
    discovery: str = spec_field(
        "service",
        "DDS discovery: service (the Fleet's discovery Service), HOST:PORT (a discovery server "
        "there, e.g. on a node's host network) or loopback (none: DDS on the node's loopback)",
        pattern=DISCOVERY_PATTERN,
    )


@dataclass(frozen=True)
class FleetSpec:
    """The desired state of a fleet: how many agents, how they are split, how they fly."""

    agents: int = spec_field(
        0,
        "Number of cloud-controlled agents, numbered 1..agents",
        unit="agents",
        minimum=0,
        maximum=100000,
        required=True,
        scale=True,
    )
    agent_max: int = spec_field(
        7,
        "Largest number of agents one CNMPC may control",
        unit="agents",
        minimum=1,
        maximum=1000,
    )
    replicas: int = spec_field(
        1,
        "Pods per CNMPC Deployment",
        unit="pods",
        minimum=1,
        maximum=10,
    )
    image: str = spec_field(
        "cnmpc-fleet:0.1.0",
        "Container image of the CNMPC pods",
        pattern=r"^\S+$",
    )
    nmpc: NmpcSpec = spec_field(NmpcSpec(), "CNMPC arguments (horizon, rate, cost, bounds)")
    resources: ResourceModel = spec_field(
        ResourceModel(), "Resource model of one CNMPC (paper Eq. 1-2)"
    )
    failsafe: FailsafeSpec = spec_field(FailsafeSpec(), "Onboard failsafe timings")
    adaptive: AdaptiveSpec = spec_field(
        AdaptiveSpec(), "Adaptive scheduling from measured solve times (beyond the paper)"
    )
    pods: PodSpec = spec_field(PodSpec(), "Network, probe port and placement of the CNMPC pods")


CROSS_FIELD_RULES: dict[type, tuple[CrossFieldRule, ...]] = {
    AdaptiveSpec: (
        CrossFieldRule(
            "self.release < self.threshold",
            "release must be below threshold",
            lambda a: a.release < a.threshold,
            "release",
        ),
    ),
    ResourceModel: (
        CrossFieldRule(
            "self.cpuMin <= self.cpuMax",
            "cpuMin must not exceed cpuMax",
            lambda r: r.cpu_min <= r.cpu_max,
            "cpuMin",
        ),
        CrossFieldRule(
            "self.memMin <= self.memMax",
            "memMin must not exceed memMax",
            lambda r: r.mem_min <= r.mem_max,
            "memMin",
        ),
        CrossFieldRule(
            "self.cpuMin <= self.cpuCap",
            "cpuMin must not exceed cpuCap",
            lambda r: r.cpu_min <= r.cpu_cap,
            "cpuCap",
        ),
        CrossFieldRule(
            "self.memMin <= self.memCap",
            "memMin must not exceed memCap",
            lambda r: r.mem_min <= r.mem_cap,
            "memCap",
        ),
    ),
    NmpcSpec: (
        CrossFieldRule(
            "self.timeBudget <= self.samplingTime",
            "timeBudget must not exceed samplingTime",
            lambda n: n.time_budget <= n.sampling_time,
            "timeBudget",
        ),
    ),
    InputBounds: (
        CrossFieldRule(
            "self.thrustMin < self.thrustMax",
            "thrustMin must be below thrustMax",
            lambda b: b.thrust_min < b.thrust_max,
            "thrustMin",
        ),
    ),
    FailsafeSpec: (
        CrossFieldRule(
            "self.holdAfter < self.landAfter",
            "holdAfter must be below landAfter",
            lambda f: f.hold_after < f.land_after,
            "holdAfter",
        ),
    ),
}
"""Rules between sibling fields; the CRD carries them as x-kubernetes-validations (CEL)."""

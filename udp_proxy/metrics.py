"""Render the proxy's counters and link estimates in the Prometheus text format (pure).

Every drop reason is exported even at zero, so a dashboard can list them before the first
drop and `rate()` sees the series from the start (Prometheus' advice on missing series).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

from udp_proxy.core import Snapshot, UplinkDrop
from udp_proxy.routing import CommandDrop
from udp_proxy.wire import DropReason

PREFIX = "fleet_proxy_"
Labels = Mapping[str, str]
Sample = tuple[Labels, float]


@dataclass(frozen=True)
class ShellCounters:
    """What only the shell counts: the socket and the ROS side."""

    datagrams_sent: int = 0
    send_errors: int = 0
    publish_errors: int = 0
    receive_errors: int = 0
    state_errors: int = 0
    unknown_budget_exhausted: int = 0
    uptime_s: float = 0.0


def render(snapshot: Snapshot, shell: ShellCounters, now_ns: int) -> str:
    """Return the whole /metrics page."""
    lines: list[str] = []
    for name, kind, help_text, samples in _families(snapshot, shell, now_ns):
        lines.append(f"# HELP {PREFIX}{name} {help_text}")
        lines.append(f"# TYPE {PREFIX}{name} {kind}")
        lines.extend(f"{PREFIX}{name}{_labels(labels)} {_value(v)}" for labels, v in samples)
    return "\n".join(lines) + "\n"


Family = tuple[str, str, str, list[Sample]]


def _families(snapshot: Snapshot, shell: ShellCounters, now_ns: int) -> Iterable[Family]:
    stats = snapshot.stats
    yield "uptime_seconds", "gauge", "Seconds since the proxy started.", [({}, shell.uptime_s)]
    yield _counter("datagrams_received", "Datagrams received.", stats.datagrams)
    yield _counter("datagrams_sent", "Command datagrams sent.", shell.datagrams_sent)
    yield _counter("send_errors", "Datagrams the socket refused to send.", shell.send_errors)
    yield _counter("receive_errors", "Socket errors while receiving.", shell.receive_errors)
    yield _counter("publish_errors", "ROS messages that failed to publish.", shell.publish_errors)
    yield _counter("state_errors", "State file reads or writes that failed.", shell.state_errors)
    yield _counter(
        "unknown_budget_exhausted",
        "Times the socket of not yet authenticated sources was left unread, its budget spent "
        "(the kernel drops what overflows it).",
        shell.unknown_budget_exhausted,
    )
    yield _counter(
        "instance_failovers",
        "Times a standby controller instance took an agent over from a silent one.",
        stats.instance_failovers,
    )
    yield (
        "frames_accepted_total",
        "counter",
        "Authenticated uplink frames, by type.",
        [({"type": t}, float(n)) for t, n in sorted(stats.accepted.items())],
    )
    drops = dict(snapshot.codec_drops)
    drops.update({reason.value: stats.uplink_drops[reason] for reason in UplinkDrop})
    yield (
        "frames_dropped_total",
        "counter",
        "Received datagrams dropped, by reason (udp_proxy/wire/README.md, udp_proxy/README.md).",
        [({"reason": r}, float(drops.get(r, 0))) for r in _drop_reasons()],
    )
    yield (
        "commands_forwarded_total",
        "counter",
        "Commands sent to agents, by controller.",
        [({"controller": c}, float(n)) for c, n in sorted(stats.forwarded.items())],
    )
    yield (
        "commands_dropped_total",
        "counter",
        "Commands not sent, by reason (the assignment protocol, docs/architecture.md).",
        [({"reason": r.value}, float(stats.dropped[r])) for r in CommandDrop],
    )
    yield from _assignment_families(snapshot)
    yield from _agent_families(snapshot, now_ns)


def _drop_reasons() -> list[str]:
    return [reason.value for reason in DropReason] + [reason.value for reason in UplinkDrop]


def _counter(name: str, help_text: str, value: int) -> Family:
    return f"{name}_total", "counter", help_text, [({}, float(value))]


def _assignment_families(snapshot: Snapshot) -> Iterable[Family]:
    generation = snapshot.assignment_generation
    yield (
        "assignment_generation",
        "gauge",
        "Generation of the assignment in force (NaN before the first).",
        [({}, math.nan if generation is None else float(generation))],
    )
    counts = snapshot.assignments
    yield (
        "assignments_total",
        "counter",
        "Assignments received, by outcome.",
        [
            ({"outcome": "accepted"}, float(counts.accepted)),
            ({"outcome": "stale"}, float(counts.stale)),
            ({"outcome": "other_fleet"}, float(counts.other_fleet)),
        ],
    )
    yield _counter(
        "assignment_conflicts",
        "Agents listed under two controllers in one assignment (left without owner).",
        counts.conflicts,
    )


def _agent_families(snapshot: Snapshot, now_ns: int) -> Iterable[Family]:
    links = sorted(snapshot.links, key=lambda link: link.agent_id)

    def per_agent(values: Iterable[tuple[int, float]]) -> list[Sample]:
        return [({"agent": str(agent)}, value) for agent, value in values]

    reachable = per_agent((k.agent_id, float(k.address is not None)) for k in links)
    yield "agent_reachable", "gauge", "1 while the agent's return address is known.", reachable
    age = per_agent((k.agent_id, (now_ns - k.last_seen_ns) * 1e-9) for k in links)
    yield "agent_last_seen_age_seconds", "gauge", "Seconds since the agent's last frame.", age
    for name, attribute, help_text in _ESTIMATES:
        samples = per_agent((k.agent_id, float(getattr(k, attribute))) for k in links)
        kind = "counter" if name.endswith("_total") else "gauge"
        yield f"agent_{name}", kind, help_text, samples
    active: list[Sample] = [
        ({"agent": str(agent), "controller": pair.controller}, float(pair.generation))
        for agent, pair in sorted(snapshot.active.items())
    ]
    yield "agent_active_generation", "gauge", "Generation of the controller commanding it.", active
    drivers: list[Sample] = [
        ({"agent": str(agent), "instance": instance}, 1.0)
        for agent, instance in sorted(snapshot.drivers.items())
    ]
    yield (
        "agent_driver_instance",
        "gauge",
        "1 for the controller instance whose commands reach the agent (hot standby).",
        drivers,
    )


_ESTIMATES = (
    ("uplink_delay_seconds", "uplink_delay", "Median uplink delay (needs synced clocks)."),
    ("downlink_delay_seconds", "downlink_delay", "Median downlink delay the agent reported."),
    ("round_trip_seconds", "round_trip", "Median network round trip the agent measured."),
    ("loss_up_ratio", "loss_up", "Uplink frames lost over the sliding window."),
    ("loss_down_ratio", "loss_down", "Commands lost over the window of link reports."),
    ("packets_up_total", "packets_up", "Authenticated frames received from the agent."),
    ("packets_down_total", "packets_down", "Commands sent to the agent."),
)


def _labels(labels: Labels) -> str:
    if not labels:
        return ""
    inner = ",".join(f'{key}="{_escape(value)}"' for key, value in labels.items())
    return "{" + inner + "}"


def _escape(value: str) -> str:
    return value.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n")


def _value(value: float) -> str:
    if math.isnan(value):
        return "NaN"
    if math.isinf(value):
        return "+Inf" if value > 0 else "-Inf"
    if value == int(value) and abs(value) < 2**53:
        return str(int(value))
    return repr(value)

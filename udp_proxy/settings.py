"""Every setting of `fleet proxy`, read in one place from flags and environment, then checked.

Flags win over environment variables (set by a Deployment), which win over the defaults.
An invalid value is refused with a message naming the flag (or variable) and the range.
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

from cnmpc_fleet.cli_support.spec_args import spec_from_args
from cnmpc_fleet.spec.model import FailsafeSpec
from cnmpc_fleet.spec.parse import SpecError
from udp_proxy.core import CoreConfig
from udp_proxy.link_state import Address, LinkWindows
from udp_proxy.shards import MAX_WORKERS
from udp_proxy.wire import DEFAULT_WINDOW

ENV_LISTEN = "FLEET_PROXY_LISTEN"
ENV_METRICS = "FLEET_PROXY_METRICS"
ENV_FLEET = "FLEET_NAME"
ENV_STATE = "FLEET_PROXY_STATE"
ENV_WORKERS = "FLEET_PROXY_WORKERS"
DEFAULT_LISTEN = "127.0.0.1:9000"
DEFAULT_METRICS = "127.0.0.1:9100"
METRICS_OFF = "off"


class SettingsError(ValueError):
    """A setting is out of range; the message names the flag or variable."""


@dataclass(frozen=True)
class ProxySettings:
    """What one proxy process runs with."""

    listen: Address
    """UDP endpoint all agents send to (port 0: any free port, logged)."""
    key_file: Path | None
    """Link key file; None: $FLEET_LINK_KEY_FILE or $FLEET_LINK_KEY (udp_proxy.wire.load_key)."""
    metrics: Address | None
    """HTTP endpoint of /metrics and /healthz; None: no server."""
    fleet: str | None
    """Only assignments of this fleet are taken; None: any."""
    link_rate: float = 5.0
    """Hz at which each agent's LinkState is published."""
    max_agent_id: int = 100_000
    """Highest agent id accepted (the Fleet spec's maximum number of agents)."""
    receive_buffer: int = 1 << 22
    """Bytes of socket receive buffer: the one socket queues every agent's frames."""
    windows: LinkWindows = field(default_factory=LinkWindows)
    replay_window: int = DEFAULT_WINDOW
    state_file: Path | None = None
    """Where the routing state and replay floors are kept across restarts; None: nowhere."""
    state_interval: float = 0.5
    """Seconds between saves of the state file (frames accepted since the last save are
    the only ones a restart could let through once more)."""
    workers: int = 1
    """Proxy processes sharing the UDP port, each agent steered to one (`shards`)."""
    failsafe: FailsafeSpec = field(default_factory=FailsafeSpec)
    """The Fleet's ``spec.failsafe`` (``--spec`` or ``--failsafe-*``), sent to every agent."""
    command_key_file: Path | None = None
    """``--command-key FILE``; else $FLEET_COMMAND_KEY_FILE or $FLEET_COMMAND_KEY."""
    command_key: bytes | None = field(default=None, repr=False)
    """The fleet's command key (loaded by the shell): only commands it verifies are
    forwarded; None: commands are not authenticated (logged as a warning at start)."""
    instance_failover: float = 0.15
    """Seconds of silence from the controller instance driving an agent before another
    instance of that controller takes over (hot standby, ``spec.replicas > 1``)."""
    standby: bool = False
    """Wait warm while another proxy holds ``listen`` and take the port over the moment it
    is freed (a hot standby: `udp_proxy.proxy`, "Standby")."""
    log_level: str = "INFO"

    def validate(self) -> None:
        """Raise SettingsError naming the first setting outside its range."""
        _check(
            0 < self.link_rate <= 100 and math.isfinite(self.link_rate),
            "--link-rate",
            "(0, 100] Hz",
            self.link_rate,
        )
        _check(
            1 <= self.max_agent_id <= 2**32 - 1,
            "--max-agent-id",
            "1..4294967295",
            self.max_agent_id,
        )
        _check(
            1 << 16 <= self.receive_buffer <= 1 << 30,
            "--receive-buffer",
            "64 KiB..1 GiB",
            self.receive_buffer,
        )
        for name, low, high in _WINDOW_BOUNDS:
            value = getattr(self.windows, name)
            _check(low <= value <= high, f"--{name}-window", f"{low}..{high}", value)
        _check(
            1 <= self.replay_window <= 1 << 16, "--replay-window", "1..65536", self.replay_window
        )
        if self.fleet is not None:
            _check(0 < len(self.fleet) <= 253, "--fleet", "1..253 characters", self.fleet)
        _check(
            0.05 <= self.state_interval <= 60, "--state-interval", "0.05..60 s", self.state_interval
        )
        _check(1 <= self.workers <= MAX_WORKERS, "--workers", f"1..{MAX_WORKERS}", self.workers)
        _check(
            0.01 <= self.instance_failover <= 10 and math.isfinite(self.instance_failover),
            "--instance-failover",
            "0.01..10 s",
            self.instance_failover,
        )
        _check(
            not (self.standby and self.workers > 1),
            "--standby",
            "used with one worker (a worker group is not taken over)",
            f"--workers {self.workers}",
        )
        _check(
            not (self.standby and self.listen[1] == 0),
            "--standby",
            "given a fixed --listen port (port 0 is never taken)",
            format_address(self.listen),
        )

    def core(self) -> CoreConfig:
        """Return the part of the settings the pure core uses."""
        return CoreConfig(
            self.fleet,
            self.max_agent_id,
            self.windows,
            self.replay_window,
            self.failsafe,
            command_key=self.command_key,
            instance_failover=self.instance_failover,
        )

    def describe(self) -> str:
        """Return the settings as one line of JSON, for the start log."""
        data: dict[str, Any] = asdict(self)
        data["command_key"] = "set" if self.command_key else None
        data["listen"] = format_address(self.listen)
        data["metrics"] = METRICS_OFF if self.metrics is None else format_address(self.metrics)
        return json.dumps(data, default=str, sort_keys=True)

    @classmethod
    def from_args(cls, args: argparse.Namespace, environ: Mapping[str, str]) -> ProxySettings:
        """Build the settings from parsed flags and the environment, and check them."""
        listen_text, listen_source = _pick(args.listen, environ, ENV_LISTEN, DEFAULT_LISTEN)
        metrics_text, metrics_source = _pick(args.metrics, environ, ENV_METRICS, DEFAULT_METRICS)
        fleet, _ = _pick(args.fleet, environ, ENV_FLEET, "")
        state, _ = _pick(args.state, environ, ENV_STATE, "")
        workers, workers_source = _pick(args.workers, environ, ENV_WORKERS, "1")
        if not workers.isdigit():
            raise SettingsError(f"{workers_source}: must be an integer, got {workers!r}")
        try:
            failsafe = spec_from_args(args, fixed={"agents": 0}).failsafe
        except SpecError as error:
            raise SettingsError(str(error)) from error
        settings = cls(
            listen=parse_address(listen_text, listen_source),
            key_file=args.key,
            metrics=None
            if metrics_text == METRICS_OFF
            else parse_address(metrics_text, metrics_source),
            fleet=fleet or None,
            link_rate=args.link_rate,
            max_agent_id=args.max_agent_id,
            receive_buffer=args.receive_buffer,
            windows=LinkWindows(
                loss=args.loss_window,
                delay=args.delay_window,
                reports=args.reports_window,
                odometry=args.odometry_window,
            ),
            replay_window=args.replay_window,
            state_file=Path(state) if state else None,
            state_interval=args.state_interval,
            workers=int(workers),
            failsafe=failsafe,
            command_key_file=args.command_key,
            instance_failover=args.instance_failover,
            standby=args.standby,
            log_level=args.log_level,
        )
        settings.validate()
        return settings


_WINDOW_BOUNDS = (
    ("loss", 10, 100_000),
    ("delay", 1, 10_000),
    ("reports", 2, 10_000),
    ("odometry", 1, 10_000),
)


def _pick(
    flag: str | None, environ: Mapping[str, str], variable: str, default: str
) -> tuple[str, str]:
    """Return the value and where it came from: the flag, then the variable, then the default."""
    if flag is not None:
        return flag, _FLAG_OF.get(variable, variable)
    if environ.get(variable):
        return environ[variable], variable
    return default, _FLAG_OF.get(variable, variable)


_FLAG_OF = {
    ENV_LISTEN: "--listen",
    ENV_METRICS: "--metrics",
    ENV_FLEET: "--fleet",
    ENV_STATE: "--state",
    ENV_WORKERS: "--workers",
}


def _check(condition: bool, name: str, allowed: str, value: object) -> None:
    if not condition:
        raise SettingsError(f"{name}: must be {allowed}, got {value!r}")


def parse_address(text: str, source: str) -> Address:
    """Parse HOST:PORT (port 0..65535, 0 = any free port); ``source`` names the setting."""
    host, _, port = text.rpartition(":")
    if not host or not port.isdigit() or int(port) > 65535:
        raise SettingsError(f"{source}: must be HOST:PORT with port 0..65535, got {text!r}")
    return ("127.0.0.1" if host == "localhost" else host), int(port)


def default(name: str) -> Any:
    """Return the default of the setting ``name`` (the CLI's flag defaults come from here)."""
    return {f.name: f.default for f in fields(ProxySettings)}[name]


def format_address(address: Address) -> str:
    """Return HOST:PORT."""
    return f"{address[0]}:{address[1]}"

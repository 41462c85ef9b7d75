"""`fleet cnmpc`: run one CNMPC controller as a ROS 2 node."""

from __future__ import annotations

import argparse
import dataclasses
import logging
import os
import re
import signal
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cnmpc_fleet.cli_support.argtypes import int_list
from cnmpc_fleet.cli_support.errors import fail
from cnmpc_fleet.cli_support.spec_args import add_spec_arguments, spec_from_args
from cnmpc_fleet.command_auth import ENV_COMMAND_KEY, ENV_COMMAND_KEY_FILE
from cnmpc_fleet.contracts import INSTANCE_ENV, instance_controller_id, instance_id
from cnmpc_fleet.spec.model import FleetSpec
from cnmpc_fleet.spec.parse import SpecError
from udp_proxy.wire.keys import LinkKeyError, load_optional_key

LOG = logging.getLogger("cnmpc_node")


@dataclass(frozen=True)
class CnmpcSettings:
    """Everything `fleet cnmpc` runs with, validated in one place."""

    controller: str
    agents: tuple[int, ...]
    generation: int
    spec: FleetSpec
    http_host: str
    http_port: int
    command_key_file: Path | None = None
    instance: str = ""
    """This instance of a replicated controller ("" when it runs alone)."""
    use_sim_time: bool = False


def add_subcommand(subparsers: Any) -> None:
    """Register ``cnmpc`` on the ``fleet`` parser."""
    parser = subparsers.add_parser(
        "cnmpc",
        help="run one CNMPC controller node",
        description="Solve one multi-UAV NMPC for the given agents at nmpc.samplingTime; "
        "subscribe /uav<i>/odometry, /uav<i>/reference, /uav<i>/link; publish /uav<i>/command "
        "and /fleet/controller_status; serve /healthz, /readyz and /metrics.",
    )
    parser.add_argument("--controller", required=True, help="controller name, e.g. cnmpc-1")
    parser.add_argument(
        "--agent-ids",
        dest="agent_ids",
        type=int_list(1, 100_000),
        required=True,
        metavar="I,J,...",
        help="ids of the agents this controller flies, comma-separated, e.g. 3,4,5",
    )
    parser.add_argument(
        "--generation",
        type=int,
        default=0,
        help="assignment generation of this controller's agent set",
    )
    parser.add_argument(
        "--http",
        default="127.0.0.1:8080",
        metavar="HOST:PORT",
        help="health/metrics endpoint (0.0.0.0:8080 in a pod)",
    )
    parser.add_argument(
        "--command-key",
        type=Path,
        metavar="FILE",
        help="sign every command with the fleet's command key (default: "
        "$FLEET_COMMAND_KEY_FILE, $FLEET_COMMAND_KEY; none: commands are unsigned)",
    )
    parser.add_argument(
        "--instance",
        metavar="NAME",
        help=f"this instance of a replicated controller (default ${INSTANCE_ENV}, in a pod its "
        "name; the last dash-separated part is used): its commands carry "
        "<controller>#<instance> and the proxy forwards one instance per agent at a time",
    )
    parser.add_argument(
        "--use-sim-time",
        action="store_true",
        help="take the time from the odometry stamps (a stepped simulation's clock, as ROS's "
        "use_sim_time): step once per control tick when every agent's odometry of that tick "
        "has arrived, with no wall-clock solve budget (each solve runs to convergence) and no "
        "delay compensation; for a simulation that waits for the commands (`fleet demo "
        "--sim-time`), never for real vehicles",
    )
    add_spec_arguments(parser, sections=("nmpc",))
    parser.set_defaults(func=run)


def settings_from_args(
    args: argparse.Namespace, environ: dict[str, str] | None = None
) -> CnmpcSettings:
    """Validate the arguments; raise SpecError naming the bad one."""
    agents = tuple(args.agent_ids)
    named = getattr(args, "instance", None) or (environ or {}).get(INSTANCE_ENV, "")
    instance = instance_id(named) if named else ""
    if named and not re.fullmatch(r"[A-Za-z0-9_.]+", instance):
        raise SpecError("--instance", f"must end in letters, digits, '_' or '.' (got {named!r})")
    if len(instance_controller_id(args.controller, instance).encode("utf-8")) > 32:
        raise SpecError(
            "--instance", f"{args.controller}#{instance} is over the 32 bytes of a controller id"
        )
    if args.generation < 0:
        raise SpecError("--generation", "must be >= 0")
    host, _, port = args.http.rpartition(":")
    if not host or not port.isdigit():
        raise SpecError("--http", f"must be HOST:PORT (got {args.http!r})")
    spec = spec_from_args(args, fixed={"agents": len(agents)})
    return CnmpcSettings(
        args.controller,
        agents,
        args.generation,
        spec,
        host,
        int(port),
        args.command_key,
        instance,
        args.use_sim_time,
    )


def node_name(controller: str) -> str:
    """Return the ROS node name of a controller: `cnmpc-1` -> `cnmpc_1`."""
    return re.sub(r"[^A-Za-z0-9_]", "_", controller)


def with_ros_parameters(settings: CnmpcSettings, transport: Any) -> CnmpcSettings:
    """Declare the `nmpc` settings as ROS parameters; return the settings with their values.

    The flags' values are the defaults, so `--ros-args -p nmpc.horizon:=30` wins over
    `--nmpc-horizon`; the identity (controller, agents, generation) is declared read-only too,
    so `ros2 param get` shows who the node is.
    """
    from cnmpc_fleet.ros.spec_params import apply_parameters, spec_parameters
    from cnmpc_fleet.ros.transport import Parameter

    declared = spec_parameters(settings.spec, "nmpc")
    identity = [
        Parameter("controller", settings.controller, "controller name in the fleet's plan"),
        Parameter("agents", ",".join(map(str, settings.agents)), "agent ids this node flies"),
        Parameter("generation", settings.generation, "assignment generation of its agent set"),
    ]
    values = transport.declare_parameters([*identity, *(p for _, p in declared)])
    spec = apply_parameters(settings.spec, declared, values)
    return dataclasses.replace(settings, spec=spec)


def run(args: argparse.Namespace) -> int:
    """Build the controller (solver built and warmed up once), then control until SIGTERM."""
    from cnmpc_fleet.http.probes import ProbeServer
    from cnmpc_fleet.ros import open_transport
    from cnmpc_node import condensed, native
    from cnmpc_node.controller import CnmpcController
    from cnmpc_node.node import QUIET_TICKS, CnmpcNode, NodeIdentity

    try:
        settings = settings_from_args(args, dict(os.environ))
        command_key = load_optional_key(
            settings.command_key_file, os.environ, ENV_COMMAND_KEY, ENV_COMMAND_KEY_FILE
        )
    except (SpecError, LinkKeyError) as error:
        fail("fleet cnmpc", str(error))
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    transport = open_transport(node_name(settings.controller))
    try:
        settings = with_ros_parameters(settings, transport)
    except (SpecError, ValueError) as error:
        transport.close()
        fail("fleet cnmpc", str(error))
    LOG.info("settings: %s", settings)
    controller = CnmpcController(
        settings.spec.nmpc,
        settings.agents,
        late_safe=True,
        wall_budget=not settings.use_sim_time,
    )
    LOG.info("rollouts: %s", native.summary(native.loaded(), native.CACHE))
    LOG.info("qp solver: %s", condensed.qp_backend())
    node = CnmpcNode(
        NodeIdentity(settings.controller, settings.agents, settings.generation, settings.instance),
        transport,
        controller,
        command_key=command_key,
        use_sim_time=settings.use_sim_time,
        quiet_ticks=0 if settings.use_sim_time else QUIET_TICKS,  # a stepped sim waits
    )
    probes = ProbeServer(
        settings.http_host,
        settings.http_port,
        healthy=node.healthy,
        ready=lambda: node.ready,
        metrics=node.metrics,
    ).start()
    signal.signal(signal.SIGTERM, lambda *_: node.stop())
    node.start()
    try:
        node.run()
    except KeyboardInterrupt:
        pass
    finally:
        probes.close()
        transport.close()
    return 0

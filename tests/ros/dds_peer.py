"""Run a second DDS process for the loopback tests.

Usage:
  dds_peer.py echo IN_TOPIC OUT_TOPIC MODULE:CLASS   republish every IN_TOPIC message on OUT_TOPIC
  dds_peer.py latch TOPIC ROS_TYPE                   publish ros_samples.ALL[ROS_TYPE]() latched

Prints `sockets FAMILY:ADDRESS:PORT ...` and then `ready` once its endpoints exist. Exits when
its standard input closes or after LIFETIME_S, so it can never outlive a test for long.
"""

from __future__ import annotations

import importlib
import sys
import threading

import ros_samples
from ros_netcheck import udp_sockets

from cnmpc_fleet.ros.transport import LATCHED, Transport, open_transport

LIFETIME_S = 120.0


def start(transport: Transport, mode: str, args: list[str]) -> None:
    """Create the endpoints of `mode` on `transport`."""
    if mode == "echo":
        in_topic, out_topic, type_path = args
        module_name, class_name = type_path.split(":")
        msg_type = getattr(importlib.import_module(module_name), class_name)
        echo = transport.publisher(out_topic, msg_type)
        transport.subscribe(in_topic, msg_type, echo.publish)
    elif mode == "latch":
        topic, ros_type = args
        sample = ros_samples.ALL[ros_type]()
        transport.publisher(topic, type(sample), LATCHED).publish(sample)
    else:
        raise SystemExit(f"unknown mode {mode!r}")


def main(argv: list[str]) -> int:
    with open_transport("dds_peer") as transport:
        start(transport, argv[0], argv[1:])
        sockets = " ".join(f"{s.family}:{s.address}:{s.port}" for s in udp_sockets())
        print(f"sockets {sockets}", flush=True)
        print("ready", flush=True)
        stdin_closed = threading.Event()

        def watch_stdin() -> None:
            sys.stdin.read()
            stdin_closed.set()

        threading.Thread(target=watch_stdin, daemon=True).start()
        stdin_closed.wait(LIFETIME_S)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

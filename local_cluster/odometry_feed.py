"""Publish agents' odometry on DDS until SIGTERM: the proxy's side of the real-node tests and
of `fleet bench pods`, as a client of the node's discovery server.

    python -m local_cluster.odometry_feed [--rate HZ] AGENT...

Run by :func:`local_cluster.node_discovery.odometry_feed` in a child process with the client
environment: Fast DDS loads its XML profiles once per process, so a process that already made
a participant with the loopback profile (a test session) cannot make a discovery-server client
any more. Agent ``i`` hovers 1 m up at x = 2i (no two closer than rSafe), stamped now.
"""

from __future__ import annotations

import argparse
import signal
import threading
import time
from collections.abc import Sequence


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m local_cluster.odometry_feed")
    parser.add_argument("--rate", type=float, default=20.0, help="samples per agent per second")
    parser.add_argument("agents", type=int, nargs="+")
    args = parser.parse_args(argv)
    from cnmpc_fleet.ros import open_transport
    from cnmpc_fleet.ros.msgs import Header, Odometry, Point, Pose, PoseWithCovariance, Time

    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    transport = open_transport("odometry_feed")
    publishers = {a: transport.publisher(f"/uav{a}/odometry", Odometry) for a in args.agents}
    try:
        while not stop.wait(1.0 / args.rate):
            now = time.time_ns()
            stamp = Time(sec=now // 10**9, nanosec=now % 10**9)
            for agent, publisher in publishers.items():
                publisher.publish(
                    Odometry(
                        header=Header(stamp=stamp, frame_id="world"),
                        child_frame_id=f"uav{agent}/base_link",
                        pose=PoseWithCovariance(pose=Pose(position=Point(x=2.0 * agent, z=1.0))),
                    )
                )
    finally:
        transport.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

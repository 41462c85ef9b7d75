"""Measure the robots' link with real UDP: an echo server and a client timing round trips.

``python -m fleet_app.experiment.probe echo HOST PORT`` answers every datagram with itself;
``... ping HOST PORT --count N --interval S`` sends numbered datagrams and prints a JSON line:
the round trip of every answer [ms] (NaN for a lost one). Each end runs in its namespace.
"""

from __future__ import annotations

import argparse
import json
import math
import socket
import struct
import sys
import time

_FRAME = struct.Struct("!Iq")


def echo(host: str, port: int) -> None:
    """Answer every datagram on ``host:port`` with itself, until killed."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind((host, port))
        print("ready", flush=True)
        while True:
            data, peer = sock.recvfrom(2048)
            sock.sendto(data, peer)


def ping(host: str, port: int, count: int, interval: float, timeout: float) -> list[float]:
    """Return the round trip [ms] of ``count`` datagrams, NaN for each one never answered."""
    rtts = [math.nan] * count
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.setblocking(False)
        start = time.monotonic()
        sent = 0
        deadline = start + count * interval + timeout
        while time.monotonic() < deadline:
            now = time.monotonic()
            if sent < count and now >= start + sent * interval:
                sock.sendto(_FRAME.pack(sent, time.monotonic_ns()), (host, port))
                sent += 1
            try:
                data = sock.recv(2048)
            except BlockingIOError:
                time.sleep(min(interval / 4, 0.001))
                continue
            index, stamp = _FRAME.unpack(data[: _FRAME.size])
            if 0 <= index < count:
                rtts[index] = (time.monotonic_ns() - stamp) / 1e6
            if sent == count and not any(math.isnan(r) for r in rtts):
                break
    return rtts


def main(argv: list[str] | None = None) -> int:
    """Run ``echo`` or ``ping`` from the command line."""
    parser = argparse.ArgumentParser(prog="python -m fleet_app.experiment.probe")
    parser.add_argument("mode", choices=("echo", "ping"))
    parser.add_argument("host")
    parser.add_argument("port", type=int)
    parser.add_argument("--count", type=int, default=200)
    parser.add_argument("--interval", type=float, default=0.01)
    parser.add_argument("--timeout", type=float, default=2.0)
    args = parser.parse_args(argv)
    if args.mode == "echo":
        echo(args.host, args.port)
        return 0
    rtts = ping(args.host, args.port, args.count, args.interval, args.timeout)
    print(json.dumps({"rtt_ms": [None if math.isnan(r) else r for r in rtts]}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

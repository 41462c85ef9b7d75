"""The link emulator: hold every packet of the robots' link in the kernel for its delay.

Runs inside the robots' network namespace (`robotnet.py` starts it there), bound to two
netfilter queues: uplink (packets leaving the robots' veth) and downlink (packets arriving
on it). Each queued packet gets its release time from the direction's `DelayLine`; the
emulator answers ``accept`` at that time, or ``drop`` at once for a lost packet. Packets
never leave user space's hands: only their ids do (`NFQNL_COPY_META`).

``python -m fleet_app.experiment.emulator --profile JSON --ready FILE --stats FILE``;
it writes ``--ready`` once both queues are bound, and its counters to ``--stats`` on SIGTERM.
"""

from __future__ import annotations

import argparse
import errno
import heapq
import json
import random
import signal
import socket
import sys
import time
from pathlib import Path
from typing import Any

from fleet_app.experiment.link import DROP, DelayLine, Direction, LinkProfile
from fleet_app.experiment.nfqueue import (
    NETLINK_NETFILTER,
    NF_ACCEPT,
    NF_DROP,
    NetlinkError,
    Queued,
    bind_message,
    params_message,
    parse,
    verdict_message,
)

UPLINK_QUEUE = 41
DOWNLINK_QUEUE = 42
QUEUE_LENGTH = 8192


class Emulator:
    """Two delay lines on two netfilter queues, and the timer that releases their packets."""

    def __init__(self, profile: LinkProfile, seed: int | None = None) -> None:
        rng = random.Random(seed)
        self.lines = {
            UPLINK_QUEUE: DelayLine(profile.uplink, random.Random(rng.random())),
            DOWNLINK_QUEUE: DelayLine(profile.downlink, random.Random(rng.random())),
        }
        self.late_ns = {queue: 0 for queue in self.lines}
        self.sock = socket.socket(socket.AF_NETLINK, socket.SOCK_RAW, NETLINK_NETFILTER)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self.sock.bind((0, 0))
        self.seq = 0
        self.overruns = 0
        self.pending: list[tuple[int, int, int]] = []
        for queue in self.lines:
            self._request(bind_message(queue, self._next_seq()))
            self._request(params_message(queue, QUEUE_LENGTH, self._next_seq()))

    def run(self, stop: list[bool]) -> None:
        """Release and drop packets until ``stop[0]`` is set."""
        while not stop[0]:
            now = time.monotonic_ns()
            while self.pending and self.pending[0][0] <= now:
                due, queue, packet_id = heapq.heappop(self.pending)
                self.late_ns[queue] += now - due
                self._send(verdict_message(queue, packet_id, NF_ACCEPT, self._next_seq()))
            wait = (self.pending[0][0] - now) / 1e9 if self.pending else 0.2
            self.sock.settimeout(max(wait, 0.0))
            try:
                datagram = self.sock.recv(1 << 16)
            except TimeoutError:
                continue
            except OSError as error:
                if error.errno != errno.ENOBUFS:
                    raise
                self.overruns += 1
                continue
            self._take(datagram)

    def stats(self) -> dict[str, Any]:
        """Return the counters per direction."""
        names = {UPLINK_QUEUE: "uplink", DOWNLINK_QUEUE: "downlink"}
        return {
            names[queue]: {
                "admitted": line.admitted,
                "dropped": line.dropped,
                "mean_late_ms": self.late_ns[queue] / max(line.admitted, 1) / 1e6,
            }
            for queue, line in self.lines.items()
        } | {"overruns": self.overruns}

    def _take(self, datagram: bytes) -> None:
        now = time.monotonic_ns()
        for item in parse(datagram):
            if isinstance(item, Queued) and item.queue in self.lines:
                release = self.lines[item.queue].admit(now)
                if release is DROP:
                    self._send(verdict_message(item.queue, item.packet_id, NF_DROP, 0))
                else:
                    heapq.heappush(self.pending, (release, item.queue, item.packet_id))

    def _request(self, request: bytes) -> None:
        """Send a configuration request and wait for its acknowledgement."""
        self._send(request)
        self.sock.settimeout(5.0)
        while True:
            for item in parse(self.sock.recv(1 << 16)):
                if isinstance(item, NetlinkError):
                    if item.code:
                        raise OSError(item.code, f"nfqueue configuration refused: {item}")
                    return

    def _send(self, datagram: bytes) -> None:
        self.sock.sendto(datagram, (0, 0))

    def _next_seq(self) -> int:
        self.seq += 1
        return self.seq


def main(argv: list[str] | None = None) -> int:
    """Run the emulator until SIGTERM or SIGINT."""
    parser = argparse.ArgumentParser(prog="python -m fleet_app.experiment.emulator")
    parser.add_argument("--profile", required=True, help="LinkProfile.as_dict() as JSON")
    parser.add_argument("--ready", type=Path, required=True)
    parser.add_argument("--stats", type=Path, required=True)
    parser.add_argument("--seed", type=int)
    args = parser.parse_args(argv)
    data = json.loads(args.profile)
    profile = LinkProfile(Direction(**data["uplink"]), Direction(**data["downlink"]))
    profile.validate()
    emulator = Emulator(profile, args.seed)
    stop = [False]

    def _stop(*_: object) -> None:
        stop[0] = True

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    args.ready.write_text("ready\n", encoding="utf-8")
    emulator.run(stop)
    args.stats.write_text(json.dumps(emulator.stats(), indent=2) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())

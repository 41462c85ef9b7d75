"""Observe what DDS does on the network: a process's UDP sockets and the RTPS packets sent.

Test helpers only. `RtpsCapture` reads every IPv4 packet on every interface through an
AF_PACKET socket (needs CAP_NET_RAW, i.e. root, as in CI) and keeps the RTPS ones, so a test
can show both which bytes went over the wire and that none left through another interface.
"""

from __future__ import annotations

import ipaddress
import os
import socket
import struct
import threading
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType

ETH_P_IP = 0x0800
PORT_BASE, DOMAIN_GAIN = 7400, 250
DATA_SUBMESSAGE = 0x15
PID_SENTINEL = 0x0001


def domain_ports(domain_id: int) -> range:
    """Return the UDP ports Cyclone DDS's default port mapping reserves for a domain."""
    first = PORT_BASE + DOMAIN_GAIN * domain_id
    return range(first, first + DOMAIN_GAIN)


@dataclass(frozen=True)
class UdpSocket:
    """One UDP socket a process holds: its family and local address."""

    family: str
    address: str
    port: int

    @property
    def wildcard(self) -> bool:
        return ipaddress.ip_address(self.address).is_unspecified

    @property
    def loopback(self) -> bool:
        return ipaddress.ip_address(self.address).is_loopback


def _hex_address(hex_ip: str) -> str:
    """Decode the little-endian hex address format of /proc/net/udp{,6}."""
    raw = bytes.fromhex(hex_ip)
    if len(raw) == 4:
        return str(ipaddress.IPv4Address(raw[::-1]))
    words = b"".join(raw[i : i + 4][::-1] for i in range(0, 16, 4))
    return str(ipaddress.IPv6Address(words))


def udp_sockets(
    pid: int | None = None, families: tuple[str, ...] = ("udp", "udp6")
) -> list[UdpSocket]:
    """List the sockets of `families` (/proc/net tables) process `pid` (default: this) has open."""
    proc = Path(f"/proc/{pid or os.getpid()}")
    inodes = set()
    for fd in (proc / "fd").iterdir():
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[len("socket:[") : -1])
    found = []
    for family in families:
        table = proc / "net" / family
        if not table.exists():
            continue
        for line in table.read_text().splitlines()[1:]:
            cols = line.split()
            local, inode = cols[1], cols[9]
            if inode in inodes:
                hex_ip, hex_port = local.split(":")
                found.append(UdpSocket(family, _hex_address(hex_ip), int(hex_port, 16)))
    return found


@dataclass(frozen=True)
class RtpsPacket:
    """One captured RTPS datagram and the interface it was seen on."""

    interface: str
    src: str
    dst: str
    sport: int
    dport: int
    payload: bytes


def user_data_payloads(rtps: bytes) -> list[bytes]:
    """Return the serialized payloads of DATA submessages from user (non-builtin) writers.

    Follows DDSI-RTPS 2.x section 9.4: a 20-byte header, then submessages of id, flags
    (bit 0: little endian, bit 1: inline QoS, bit 2: data) and length.
    """
    payloads = []
    pos = 20
    while pos + 4 <= len(rtps):
        sub_id, flags = rtps[pos], rtps[pos + 1]
        order = "<" if flags & 1 else ">"
        (length,) = struct.unpack_from(order + "H", rtps, pos + 2)
        body = pos + 4
        end = len(rtps) if length == 0 else body + length
        writer_kind = rtps[body + 11] if body + 12 <= end else 0xFF
        if sub_id == DATA_SUBMESSAGE and flags & 0x04 and writer_kind & 0xC0 == 0:
            (to_inline_qos,) = struct.unpack_from(order + "H", rtps, body + 2)
            data = body + 4 + to_inline_qos
            if flags & 0x02:
                while True:
                    pid, plen = struct.unpack_from(order + "HH", rtps, data)
                    data += 4 + plen
                    if pid == PID_SENTINEL:
                        break
            payloads.append(rtps[data:end])
        pos = end
    return payloads


@dataclass
class RtpsCapture:
    """Record RTPS datagrams to or from `ports` on all interfaces while the context is open."""

    ports: range
    packets: list[RtpsPacket] = field(default_factory=list)
    _stop: threading.Event = field(default_factory=threading.Event)
    _thread: threading.Thread | None = None
    _sock: socket.socket | None = None

    def __enter__(self) -> RtpsCapture:
        self._sock = socket.socket(socket.AF_PACKET, socket.SOCK_DGRAM, socket.htons(ETH_P_IP))
        self._sock.settimeout(0.1)
        self._thread = threading.Thread(target=self._run, name="rtps-capture", daemon=True)
        self._thread.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self._stop.set()
        assert self._thread is not None and self._sock is not None
        self._thread.join()
        self._sock.close()

    def snapshot(self) -> list[RtpsPacket]:
        """Return the packets captured so far."""
        return list(self.packets)

    def _run(self) -> None:
        assert self._sock is not None
        while not self._stop.is_set():
            try:
                frame, meta = self._sock.recvfrom(65535)
            except TimeoutError:
                continue
            packet = self._parse(meta[0], frame)
            if packet is not None:
                self.packets.append(packet)

    def _parse(self, interface: str, ip: bytes) -> RtpsPacket | None:
        if len(ip) < 28 or ip[9] != socket.IPPROTO_UDP:
            return None
        header = (ip[0] & 0x0F) * 4
        sport, dport = struct.unpack_from("!HH", ip, header)
        payload = ip[header + 8 :]
        if not payload.startswith(b"RTPS") or (sport not in self.ports and dport not in self.ports):
            return None
        src = str(ipaddress.IPv4Address(ip[12:16]))
        dst = str(ipaddress.IPv4Address(ip[16:20]))
        return RtpsPacket(interface, src, dst, sport, dport, payload)

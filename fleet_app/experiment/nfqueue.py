"""The netfilter queue protocol (nfnetlink_queue) as pure bytes: bind, configure, verdict.

An iptables rule ``-j NFQUEUE --queue-num Q`` parks each matching packet in the kernel and
sends its metadata to the process bound to queue ``Q`` over a netlink socket; the packet
moves on (or is dropped) only when that process answers with a verdict naming its id. The
emulator uses that to delay packets without copying them (`NFQNL_COPY_META`).

Layouts from ``linux/netlink.h``, ``linux/netfilter/nfnetlink.h`` and
``linux/netfilter/nfnetlink_queue.h``: netlink headers in host byte order, the nfgenmsg
queue number and every nfqueue payload field in network byte order.
"""

from __future__ import annotations

import socket
import struct
from collections.abc import Iterator
from dataclasses import dataclass

NETLINK_NETFILTER = 12
NFNL_SUBSYS_QUEUE = 3
NFQNL_MSG_PACKET = 0
NFQNL_MSG_VERDICT = 1
NFQNL_MSG_CONFIG = 2
NFQA_PACKET_HDR = 1
NFQA_VERDICT_HDR = 2
NFQA_CFG_CMD = 1
NFQA_CFG_PARAMS = 2
NFQA_CFG_QUEUE_MAXLEN = 3
NFQNL_CFG_CMD_BIND = 1
NFQNL_CFG_CMD_UNBIND = 2
NFQNL_COPY_META = 1
NF_DROP = 0
NF_ACCEPT = 1
NLM_F_REQUEST = 0x1
NLM_F_ACK = 0x4
NLMSG_ERROR = 2
NLMSG_DONE = 3

_NLMSGHDR = struct.Struct("=IHHII")
_NFGENMSG = struct.Struct("!BBH")
_NLATTR = struct.Struct("=HH")


def _align(length: int) -> int:
    return (length + 3) & ~3


def attribute(kind: int, payload: bytes) -> bytes:
    """Return one netlink attribute, padded to 4 bytes."""
    raw = _NLATTR.pack(_NLATTR.size + len(payload), kind) + payload
    return raw + b"\0" * (_align(len(raw)) - len(raw))


def message(msg_type: int, queue: int, attributes: bytes, flags: int, seq: int) -> bytes:
    """Return one nfnetlink queue message for ``queue``."""
    body = _NFGENMSG.pack(socket.AF_UNSPEC, 0, queue) + attributes
    kind = (NFNL_SUBSYS_QUEUE << 8) | msg_type
    return _NLMSGHDR.pack(_NLMSGHDR.size + len(body), kind, flags, seq, 0) + body


def bind_message(queue: int, seq: int) -> bytes:
    """Return the request that binds this socket to ``queue``."""
    command = struct.pack("!BxH", NFQNL_CFG_CMD_BIND, socket.AF_INET)
    return message(
        NFQNL_MSG_CONFIG, queue, attribute(NFQA_CFG_CMD, command), NLM_F_REQUEST | NLM_F_ACK, seq
    )


def params_message(queue: int, max_length: int, seq: int) -> bytes:
    """Return the request for metadata only (no packet copy) and a queue of ``max_length``."""
    params = attribute(NFQA_CFG_PARAMS, struct.pack("!IB", 0, NFQNL_COPY_META))
    length = attribute(NFQA_CFG_QUEUE_MAXLEN, struct.pack("!I", max_length))
    return message(NFQNL_MSG_CONFIG, queue, params + length, NLM_F_REQUEST | NLM_F_ACK, seq)


def verdict_message(queue: int, packet_id: int, verdict: int, seq: int) -> bytes:
    """Return the verdict (`NF_ACCEPT` or `NF_DROP`) for one queued packet."""
    payload = attribute(NFQA_VERDICT_HDR, struct.pack("!II", verdict, packet_id))
    return message(NFQNL_MSG_VERDICT, queue, payload, NLM_F_REQUEST, seq)


@dataclass(frozen=True)
class Queued:
    """A packet waiting in ``queue`` for its verdict."""

    queue: int
    packet_id: int


@dataclass(frozen=True)
class NetlinkError:
    """An error (or, with code 0, the acknowledgement) the kernel answered a request with."""

    code: int
    seq: int


def parse(datagram: bytes) -> Iterator[Queued | NetlinkError]:
    """Yield the queued packets and errors/acks in one received datagram; skip anything else."""
    offset = 0
    while offset + _NLMSGHDR.size <= len(datagram):
        length, kind, _flags, seq, _pid = _NLMSGHDR.unpack_from(datagram, offset)
        if length < _NLMSGHDR.size or offset + length > len(datagram):
            return
        body = datagram[offset + _NLMSGHDR.size : offset + length]
        if kind == NLMSG_ERROR and len(body) >= 4:
            yield NetlinkError(-struct.unpack_from("=i", body)[0], seq)
        elif kind == (NFNL_SUBSYS_QUEUE << 8) | NFQNL_MSG_PACKET and len(body) >= _NFGENMSG.size:
            queue = _NFGENMSG.unpack_from(body)[2]
            packet_id = _packet_id(body[_NFGENMSG.size :])
            if packet_id is not None:
                yield Queued(queue, packet_id)
        offset += _align(length)


def _packet_id(attributes: bytes) -> int | None:
    offset = 0
    while offset + _NLATTR.size <= len(attributes):
        length, kind = _NLATTR.unpack_from(attributes, offset)
        if length < _NLATTR.size:
            return None
        if kind & 0x3FFF == NFQA_PACKET_HDR and length >= _NLATTR.size + 4:
            return int(struct.unpack_from("!I", attributes, offset + _NLATTR.size)[0])
        offset += _align(length)
    return None

"""Several proxy processes on one UDP port, each agent always on the same one.

One proxy process is bound by its interpreter lock near 75 agents x 50 Hz through DDS
(README, `fleet bench proxy`). With ``--workers N`` the port is served by N sockets in one
`SO_REUSEPORT` group, one per worker process, and a classic-BPF program attached to the
group (`SO_ATTACH_REUSEPORT_CBPF`) picks the socket of every datagram from the agent id in
its header: worker ``(agent_id & 0xff) % N``. An agent thus always reaches the same worker,
which holds its replay window, return address, routing state and DDS endpoints, and replies
leave from the port the agent sent to, as with one process.

The parent creates the sockets (in worker order) and keeps them open, so a crashed worker is
restarted on its own socket, keeping its index in the group and the datagrams that queued
there meanwhile. A datagram too short to carry an agent id goes to worker 0, which counts it.
"""

from __future__ import annotations

import ctypes
import socket
import struct

from udp_proxy.link_state import Address

SO_ATTACH_REUSEPORT_CBPF = 51
"""Linux's socket option (asm-generic/socket.h); Python's socket module does not export it."""
AGENT_ID_OFFSET = 4
"""Byte offset of the little-endian uint32 agent id in every frame (wire/README.md)."""
MAX_WORKERS = 64

# Classic BPF opcodes (linux/bpf_common.h).
_LD_B_ABS = 0x00 | 0x10 | 0x20
_ALU_MOD_K = 0x04 | 0x90 | 0x00
_RET_A = 0x06 | 0x10


def shard_of(agent_id: int, workers: int) -> int:
    """Return the worker an agent's datagrams go to (what the BPF program computes)."""
    return (agent_id & 0xFF) % workers


def steering_program(workers: int) -> bytes:
    """Return the BPF instructions: A = payload[4] (the agent id's low byte); A %= N; ret A."""
    if not 1 <= workers <= MAX_WORKERS:
        raise ValueError(f"workers must be 1..{MAX_WORKERS}, got {workers}")

    def instruction(code: int, k: int) -> bytes:
        return struct.pack("HBBI", code, 0, 0, k)

    return (
        instruction(_LD_B_ABS, AGENT_ID_OFFSET)
        + instruction(_ALU_MOD_K, workers)
        + instruction(_RET_A, 0)
    )


def bind_shards(address: Address, workers: int, receive_buffer: int) -> list[socket.socket]:
    """Bind ``workers`` sockets to ``address`` as one steered SO_REUSEPORT group.

    Port 0 takes a free port for the first socket and binds the others to the same one.
    """
    sockets: list[socket.socket] = []
    try:
        for index in range(workers):
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sockets.append(sock)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, receive_buffer)
            port = address[1] if index == 0 else sockets[0].getsockname()[1]
            sock.bind((address[0], port))
        _attach(sockets[0], steering_program(workers))
    except OSError:
        for sock in sockets:
            sock.close()
        raise
    return sockets


def _attach(sock: socket.socket, program: bytes) -> None:
    """Attach a classic BPF program (struct sock_fprog) to the socket's reuseport group."""
    code = ctypes.create_string_buffer(program, len(program))
    fprog = struct.pack("HL", len(program) // 8, ctypes.addressof(code))
    sock.setsockopt(socket.SOL_SOCKET, SO_ATTACH_REUSEPORT_CBPF, fprog)

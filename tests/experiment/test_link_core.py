"""The emulated link's pure parts: the delay line's statistics and the nfqueue codec."""

from __future__ import annotations

import random
import statistics
import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st

from fleet_app.experiment import nfqueue
from fleet_app.experiment.link import DROP, DelayLine, Direction, LinkProfile, LinkProfileError


def test_delays_stay_in_the_configured_band_around_the_mean() -> None:
    line = DelayLine(Direction(delay_ms=20, jitter_ms=10), random.Random(1))
    delays = [(line.admit(t * 1_000_000) - t * 1_000_000) / 1e6 for t in range(5000)]  # type: ignore[operator]
    assert min(delays) >= 10 and max(delays) <= 30
    assert statistics.mean(delays) == pytest.approx(20, abs=0.5)
    assert line.admitted == 5000 and line.dropped == 0


def test_loss_drops_about_the_configured_fraction() -> None:
    line = DelayLine(Direction(delay_ms=5, jitter_ms=0, loss=0.25), random.Random(2))
    released = [line.admit(t) for t in range(4000)]
    assert released.count(DROP) == line.dropped
    assert 0.2 < line.dropped / 4000 < 0.3
    assert all(r == t + 5_000_000 for t, r in enumerate(released) if r is not DROP)


@pytest.mark.parametrize(
    ("direction", "word"),
    [
        (Direction(delay_ms=-1), "uplink delay"),
        (Direction(delay_ms=5, jitter_ms=6), "uplink jitter"),
        (Direction(loss=1.5), "uplink loss"),
    ],
)
def test_a_bad_setting_is_refused_by_name(direction: Direction, word: str) -> None:
    with pytest.raises(LinkProfileError, match=word):
        LinkProfile(uplink=direction).validate()


def _packet_message(queue: int, packet_id: int) -> bytes:
    hdr = nfqueue.attribute(nfqueue.NFQA_PACKET_HDR, struct.pack("!IHB", packet_id, 0x0800, 3))
    other = nfqueue.attribute(9, b"\x01\x02\x03")
    return nfqueue.message(nfqueue.NFQNL_MSG_PACKET, queue, other + hdr, 0, 0)


@given(
    st.lists(st.tuples(st.integers(0, 65535), st.integers(0, 2**32 - 1)), min_size=1, max_size=8)
)
def test_every_queued_packet_in_a_datagram_is_found(packets: list[tuple[int, int]]) -> None:
    datagram = b"".join(_packet_message(q, i) for q, i in packets)
    assert [(p.queue, p.packet_id) for p in nfqueue.parse(datagram)] == packets  # type: ignore[union-attr]


def test_an_error_answer_is_reported_and_garbage_ignored() -> None:
    error = struct.pack("=IHHII", 16 + 4, nfqueue.NLMSG_ERROR, 0, 7, 0) + struct.pack("=i", -1)
    assert list(nfqueue.parse(error)) == [nfqueue.NetlinkError(1, 7)]
    assert list(nfqueue.parse(b"\xff" * 40)) == []
    assert list(nfqueue.parse(_packet_message(1, 5)[:-3])) == []


def test_a_verdict_names_the_queue_and_the_packet() -> None:
    raw = nfqueue.verdict_message(42, 77, nfqueue.NF_ACCEPT, 3)
    length, kind, _flags, seq, _ = struct.unpack_from("=IHHII", raw)
    assert (length, kind, seq) == (len(raw), (3 << 8) | 1, 3)
    assert struct.unpack_from("!H", raw, 18)[0] == 42
    assert struct.unpack_from("!II", raw, 24) == (nfqueue.NF_ACCEPT, 77)

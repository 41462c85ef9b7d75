"""`fleet bench proxy` on a small load, so the benchmark cannot rot unnoticed."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from cnmpc_fleet.ros.fleet_msgs import Assignment
from cnmpc_fleet.ros.msgs import String
from cnmpc_fleet.ros.transport import LATCHED
from udp_proxy.bench import run, table_rows
from udp_proxy.bench_agents import Load
from udp_proxy.loopback_transport import LoopbackTransport


def test_the_loopback_transport_delivers_synchronously_and_latches() -> None:
    transport = LoopbackTransport()
    got: list[str] = []
    publisher = transport.publisher("/t", String)
    subscription = transport.subscribe("/t", String, lambda msg: got.append(msg.data))
    publisher.publish(String("a"))
    assert got == ["a"], "delivered before publish returned"
    assert (publisher.subscription_count(), subscription.publisher_count()) == (1, 1)
    subscription.close()
    publisher.publish(String("b"))
    assert got == ["a"]
    transport.publisher("/fleet/assignment", Assignment, LATCHED).publish(Assignment(7))
    late: list[Assignment] = []
    transport.subscribe("/fleet/assignment", Assignment, late.append, LATCHED)
    assert [a.generation for a in late] == [7], "a late subscriber gets the latched sample"


@pytest.mark.slow
def test_the_bench_measures_every_in_process_mode_at_every_load(tmp_path: Path) -> None:
    loads = [Load(agents=n, rate=50.0, seconds=1.0, warmup=0.2) for n in (2, 5)]
    result = run(loads, ["echo", "loopback"], tmp_path, print)
    stored = json.loads((tmp_path / "bench-proxy.json").read_text())
    assert [(r["mode"], r["agents"]) for r in stored["runs"]] == [
        ("echo", 2),
        ("loopback", 2),
        ("echo", 5),
        ("loopback", 5),
    ]
    for figures in result["runs"]:
        # Loss and latency are speed: the bench reports them, a busy machine raises them.
        assert figures["frames"] >= 2 * 40 and 0 <= figures["lost"] < figures["frames"]
        assert figures["round_trip_us"]["median"] > 0
        assert figures["cpu_ms_per_1000_frames"] > 0
    loopback = result["runs"][-1]
    assert loopback["proxy_us"]["count"] == loopback["frames"]
    assert len(table_rows(result)) == 4 and "targets_met" in result
    assert (tmp_path / "bench-proxy.png").stat().st_size > 10_000


@pytest.mark.slow
@pytest.mark.dds
def test_the_dds_modes_round_trip_through_the_echo_controller() -> None:
    load = Load(agents=3, rate=20.0, seconds=1.0, warmup=0.2)
    result = run([load], ["dds-baseline", "dds-sharded"], None, print)
    baseline, sharded = result["runs"]
    for figures in (baseline, sharded):
        assert figures["frames"] >= 50 and 0 <= figures["lost"] < figures["frames"]
        assert figures["round_trip_us"]["median"] > 0 and figures["cpu_ms_per_1000_frames"] > 0
    # Every command that came back carries the worker's stamps (the streams are best-effort
    # between our nodes, so a loaded machine may lose a few; `lost` counts them).
    answered = sharded["frames"] - sharded["lost"]
    assert sharded["proxy_us"]["count"] == answered, "the workers stamp every command"


@pytest.mark.slow
def test_the_storm_option_measures_each_mode_without_and_with_a_storm(tmp_path: Path) -> None:
    """F5: legitimate latency with and without a storm of hostile datagrams, in one run."""
    load = Load(agents=3, rate=50.0, seconds=1.0, warmup=0.2)
    result = run([load], ["loopback"], tmp_path, print, storm=2000.0)
    calm, stormy = result["runs"]
    assert (calm["storm"], stormy["storm"]) == (0.0, 2000.0)
    for figures in (calm, stormy):
        assert figures["frames"] >= 3 * 40
        assert figures["lost"] <= figures["frames"] // 20, "legitimate agents keep getting answers"
        assert figures["round_trip_us"]["p99"] > 0
    assert [row[2] for row in table_rows(result)] == [0.0, 2000.0]

"""`fleet sim` and `fleet bench sim` as a user runs them, on loopback."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pytest
from loopback_controller import LoopbackController

from sim import bench, cli


def fleet(argv: list[str]) -> int:
    """Parse and run like the `fleet` console script would after registering both commands."""
    parser = argparse.ArgumentParser(prog="fleet")
    subparsers = parser.add_subparsers(dest="command", required=True)
    cli.add_subcommand(subparsers)
    bench_parser = subparsers.add_parser("bench")
    bench.add_bench(bench_parser.add_subparsers(dest="bench", required=True))
    args = parser.parse_args(argv)
    return int(args.func(args))


def test_fleet_sim_flies_records_and_plots(tmp_path: Path, key: bytes) -> None:
    key_file = tmp_path / "link.key"
    key_file.write_text(key.hex())
    key_file.chmod(0o600)
    controller = LoopbackController(key)
    controller.start()
    try:
        code = fleet(
            [
                "sim",
                "--agents",
                "2",
                "--proxy",
                f"127.0.0.1:{controller.address[1]}",
                "--key",
                str(key_file),
                "--duration",
                "3",
                "--speed",
                "2",
                "--record",
                str(tmp_path / "run.npz"),
                "--plot",
                str(tmp_path / "run.png"),
                "--control-port",
                "0",
                "--record-rate",
                "50",
            ]
        )
    finally:
        controller.stop()
    assert code == 0
    record = np.load(tmp_path / "run.npz")
    assert record["positions"].shape == (150, 2, 3)
    assert len(record["min_distance"]) == 1500, "separation is recorded at physics rate"
    assert set(record["event_kind"]) >= {"join", "mode"}
    assert list(record["drop_agents"]) == [1, 2] and record["drop_counts"].sum() == 0
    assert json.loads(str(record["metadata"]))["agents"] == 2
    assert controller.odometry[1] > 100 and controller.odometry[2] > 100
    assert (tmp_path / "run.png").stat().st_size > 10_000


@pytest.mark.parametrize(
    ("flag", "value", "message"),
    [
        ("--agents", "-1", "--agents: must be 0..10000"),
        ("--physics-rate", "5", "--physics-rate: must be 10..10000 Hz"),
        ("--odometry-rate", "33", "--odometry-rate: must be a divisor of physics-rate"),
        ("--speed", "-2", "--speed: must be >= 0"),
        ("--proxy", "nowhere", "--proxy: must be HOST:PORT"),
        ("--spacing", "1.0", "--spacing: must be 1.5..100 m"),
    ],
)
def test_bad_settings_are_refused_naming_the_flag(
    flag: str, value: str, message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exit_info:
        fleet(["sim", "--agents", "1", "--proxy", "127.0.0.1:9", flag, value])
    assert exit_info.value.code == 2
    assert message in capsys.readouterr().err


def test_a_missing_key_is_explained(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.delenv("FLEET_LINK_KEY", raising=False)
    monkeypatch.delenv("FLEET_LINK_KEY_FILE", raising=False)
    with pytest.raises(SystemExit):
        fleet(["sim", "--agents", "1", "--proxy", "127.0.0.1:9"])
    assert "no link key" in capsys.readouterr().err


def test_bench_reports_real_time_factors(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert fleet(["bench", "sim", "--agents", "2", "--seconds", "0.2", "--out", str(tmp_path)]) == 0
    result = json.loads((tmp_path / "bench-sim.json").read_text())
    row = result["results"][0]
    assert row["agents"] == 2 and row["physics_rtf"] > 0 and row["full_rtf"] > 0
    assert row["join_leave"]["recompile_ms"] > 0
    assert f"result: {tmp_path / 'bench-sim.json'}" in capsys.readouterr().out

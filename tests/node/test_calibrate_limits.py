"""`fleet calibrate --limits`: the bisection and the Eq. 1b fit on a model, one real quota run."""

from __future__ import annotations

import os

import pytest

from cnmpc_fleet.spec.model import ResourceModel
from cnmpc_node.calibrate_limits import (
    QuotaRun,
    calibrate_limits,
    core_shortfall,
    fit_limits,
    limit_cores,
    measure_under_quota,
    needed_limit,
)

TS = 0.1


def model_measure(agents: int, cores: float) -> QuotaRun:
    """A controller needing 10 ms of CPU per agent per period: p95 = demand / quota share."""
    demand = 0.01 * agents
    p95 = demand / min(cores, 1.0)
    return QuotaRun(agents, cores, p95, p95, 0, 30)


def test_bisection_finds_the_smallest_fitting_limit_within_its_resolution() -> None:
    limit, runs = needed_limit(4, model_measure, TS, 0.5, 0.02, 2.0)
    # 4 agents demand 0.04 s per period; p95 <= 0.05 needs cores >= 0.04 / 0.05 = 0.8
    assert limit is not None and 0.8 <= limit <= 0.8 + (2.0 - 0.02) / 2**5
    assert len(runs) == 6
    assert needed_limit(7, model_measure, TS, 0.5, 0.02, 2.0)[0] is None


def test_the_fitted_limits_cover_every_needed_limit() -> None:
    needed = {1: 0.25, 2: 0.45, 4: 0.85, 7: 1.5}
    fitted = fit_limits(needed, ResourceModel(horizon_factor=0.5))
    assert fitted.cpu_per_agent > 0
    for count, need in needed.items():
        assert limit_cores(count, fitted) >= need - 1e-9
    assert fitted.cpu_min <= fitted.cpu_max


def test_calibration_reports_what_does_not_fit_and_when_the_machine_is_too_small() -> None:
    lines: list[str] = []
    result = calibrate_limits(
        [1, 2, 4, 7], ResourceModel(), 0.5, model_measure, lines.append, cores=2
    )
    assert result["needed_limit_cores"]["7"] is None
    assert any("7 agents miss" in note for note in result["notes"])
    assert result["agent_max"] == 4
    assert len(result["verified"]) == 3
    shortfall = core_shortfall({"3x7": [7, 7, 7]}, ResourceModel(), 2)
    assert shortfall and "this machine has 2" in shortfall[0]


@pytest.mark.slow
@pytest.mark.skipif(os.geteuid() != 0, reason="needs root to make a cgroup")
def test_a_tiny_quota_really_throttles_the_controller() -> None:
    run = measure_under_quota(2, 0.02, steps=10, horizon=10)
    assert run.throttled_periods > 0
    assert run.steps == 10 and run.p95_s > 0

"""Repeated lockstep flights: each solve timed by the median of its repeats, or none when the
flights differ in anything but time."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from cnmpc_node.closed_loop import ClosedLoopResult
from cnmpc_node.flight_repeats import fly_repeated, median_flight


def _flight(solve_times: list[float], shift: float = 0.0) -> ClosedLoopResult:
    return ClosedLoopResult(
        "swap",
        "sqp-corridor",
        solve_times=solve_times,
        cpu_times=[t * 0.9 for t in solve_times],
        iterations=[2, 1, 1],
        statuses=["converged"] * 3,
        reach_time=0.3,
        positions=[np.array([[0.0, 0.0, 1.0 + shift]]), np.array([[0.1, 0.0, 1.0]])],
        migrations=[(0, solve_times[0], solve_times[0] * 0.9)],
    )


def test_every_solve_is_the_median_of_its_repeats() -> None:
    flights = [
        _flight([0.004, 0.002, 0.009]),  # one preemption in the third solve
        _flight([0.005, 0.002, 0.003]),
        _flight([0.006, 0.001, 0.003]),
    ]
    timed = median_flight(flights)
    assert timed is not None
    assert timed.solve_times == pytest.approx([0.005, 0.002, 0.003])
    assert timed.cpu_times == pytest.approx([0.0045, 0.0018, 0.0027])
    assert timed.migrations == [(0, pytest.approx(0.005), pytest.approx(0.0045))]
    assert timed.iterations == flights[0].iterations and timed.reach_time == 0.3


@pytest.mark.parametrize(
    "other",
    [
        _flight([0.005, 0.002, 0.003], shift=1e-12),  # one plant position differs
        dataclasses.replace(_flight([0.005, 0.002, 0.003]), statuses=["converged"] * 2 + ["max"]),
        dataclasses.replace(_flight([0.005, 0.002, 0.003]), iterations=[2, 2, 1]),
        dataclasses.replace(_flight([0.005, 0.002, 0.003]), reach_time=0.4),
    ],
)
def test_flights_that_differ_but_in_time_are_not_repeats(other: ClosedLoopResult) -> None:
    assert median_flight([_flight([0.004, 0.002, 0.009]), other]) is None


def test_a_flight_that_reached_a_deadline_is_flown_once() -> None:
    flown: list[int] = []

    def fly() -> ClosedLoopResult:
        flown.append(1)
        return dataclasses.replace(_flight([0.004, 0.002, 2.0]), deadline_misses=1)

    repeated = fly_repeated(fly, 5)
    assert len(flown) == 1 and repeated.summary()["flights"] == 1
    assert repeated.result.solve_times == [0.004, 0.002, 2.0]


def test_differing_flights_keep_the_first_flights_own_times() -> None:
    flights = iter([_flight([0.004, 0.002, 0.009]), _flight([0.005, 0.002, 0.003], shift=0.1)])
    repeated = fly_repeated(lambda: next(flights), 2)
    assert not repeated.identical and repeated.result.solve_times == [0.004, 0.002, 0.009]
    assert repeated.summary()["first_flight_solve_ms"]["max"] == pytest.approx(9.0)


def test_rounds_fly_every_lockstep_flight_once_per_round() -> None:
    """A slow phase of the machine falls on one round of many entries, not on one entry."""
    from types import SimpleNamespace

    from cnmpc_node.bench_scenarios import fly_rounds

    order: list[str] = []

    def flight(name: str, late_safe: bool, misses: int) -> SimpleNamespace:
        def fly() -> ClosedLoopResult:
            order.append(name)
            return dataclasses.replace(_flight([0.004, 0.002, 0.003]), deadline_misses=misses)

        scenario_file = SimpleNamespace(scenario=SimpleNamespace(name=name))
        return SimpleNamespace(
            scenario_file=scenario_file, solver="s", late_safe=late_safe, fly=fly
        )

    flights = [flight("a", False, 0), flight("capped", False, 3), flight("late", True, 0)]
    flights.append(flight("b", False, 0))
    repeated = fly_rounds(flights, 3, lambda done, total, label: None, 12)  # type: ignore[arg-type]
    assert order == ["a", "capped", "late", "b", "a", "b", "a", "b"]
    assert [r.summary()["flights"] for r in repeated] == [3, 1, 1, 3]

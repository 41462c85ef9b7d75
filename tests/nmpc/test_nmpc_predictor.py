"""The delay predictor: it is the model rolled forward, and beats paper Eq. 4-5's Euler step."""

from __future__ import annotations

import numpy as np
import pytest

from cnmpc_fleet.spec.model import NmpcSpec
from cnmpc_node.model import NX, ModelParameters, NumericModel, hover_input
from cnmpc_node.predictor import MAX_HORIZON, DelayPredictor, SentInput, active_segments

SPEC = NmpcSpec()
PARAMS = ModelParameters.from_spec(SPEC)
DT = SPEC.sampling_time
MODEL = NumericModel(PARAMS, DT)
PREDICTOR = DelayPredictor(MODEL)
HOVER = np.tile(hover_input(PARAMS), (2, 1))


def _moving_state() -> np.ndarray:
    x = np.zeros((2, NX))
    x[:, :3] = [[0.0, 0.0, 1.0], [3.0, 1.0, 1.5]]
    x[:, 3:6] = [[1.0, -0.5, 0.2], [0.0, 0.8, 0.0]]
    x[:, 6:] = [[0.1, -0.05], [0.0, 0.2]]
    return x


def _commands(count: int) -> np.ndarray:
    rng = np.random.default_rng(11)
    u = rng.uniform([-0.3, -0.3, 7.0], [0.3, 0.3, 13.0], (count, 2, 3))
    return np.asarray(u)


def test_prediction_is_the_model_rolled_forward_under_the_sent_commands() -> None:
    x = _moving_state()
    u = _commands(3)
    queue = [SentInput(10.0 + k * DT, u[k]) for k in range(3)]
    predicted = PREDICTOR.predict(x, 10.0, 10.0 + 3 * DT, queue, HOVER)
    assert np.allclose(predicted, MODEL.rollout(x, u)[-1], atol=1e-12)


def test_a_command_switching_inside_an_interval_is_applied_from_its_time() -> None:
    x = _moving_state()
    u = _commands(2)
    queue = [SentInput(0.0, u[0]), SentInput(0.13, u[1])]
    predicted = PREDICTOR.predict(x, 0.05, 0.25, queue, HOVER)
    expected = MODEL.advance(MODEL.advance(x, u[0], 0.08), u[1], 0.12)
    assert np.allclose(predicted, expected, atol=1e-12)


def test_no_delay_predicts_the_measurement_and_the_split_sets_the_act_time() -> None:
    x = _moving_state()
    same, act_at = PREDICTOR.predict_round_trip(x, 0.0, 5.0, [], HOVER)
    assert np.array_equal(same, x) and act_at == 5.0
    _, act_at = PREDICTOR.predict_round_trip(x, 0.2, 5.0, [], HOVER, uplink_share=0.25)
    assert act_at == pytest.approx(5.15)


def test_segments_start_with_the_command_acting_at_the_measurement() -> None:
    u = _commands(3)
    queue = [SentInput(1.0, u[0]), SentInput(1.1, u[1]), SentInput(1.2, u[2])]
    segments = active_segments(queue, 1.05, 1.25, HOVER)
    assert [(round(a, 3), round(b, 3)) for a, b, _ in segments] == [
        (1.05, 1.1),
        (1.1, 1.2),
        (1.2, 1.25),
    ]
    assert np.array_equal(segments[0][2], u[0])
    assert np.array_equal(active_segments(queue, 0.5, 0.6, HOVER)[0][2], HOVER)


def _paper_prediction(x: np.ndarray, u: np.ndarray, tau: float) -> np.ndarray:
    """Paper Eq. 4-5: one Euler step of length tau with the delayed input, attitude as measured."""
    roll, pitch = x[:, 6], x[:, 7]
    body_z = np.stack(
        [np.sin(pitch) * np.cos(roll), -np.sin(roll), np.cos(pitch) * np.cos(roll)], axis=1
    )
    drag = np.asarray(PARAMS.drag)
    accel_free = u[:, 2:3] * body_z - np.array([0.0, 0.0, PARAMS.gravity])
    out = x.copy()
    out[:, 0:3] = x[:, 0:3] + x[:, 3:6] * tau
    out[:, 3:6] = (x[:, 3:6] + accel_free * tau) / (1.0 + drag * tau)
    return out


@pytest.mark.parametrize("tau", [0.1, 0.2, 0.3])
def test_prediction_error_is_far_below_the_papers_euler_step(tau: float) -> None:
    x = _moving_state()
    u = _commands(1)[0]
    fine = NumericModel(PARAMS, 0.001)
    truth = fine.advance(x, u, tau)
    ours = PREDICTOR.predict(x, 0.0, tau, [SentInput(0.0, u)], HOVER)
    paper = _paper_prediction(x, u, tau)
    our_error = np.abs(ours - truth)[:, :6].max()
    paper_error = np.abs(paper - truth)[:, :6].max()
    # RK4 at the controller's step leaves ~1e-3 m/s; one Euler step leaves 0.1-0.8 m/s here.
    assert our_error < 2e-3
    assert our_error < paper_error / 100


def test_the_predictor_work_is_bounded_whatever_the_delay_or_stamp() -> None:
    """F2: a 2^62 ns round trip (or a stamp from 1970) must not make the predictor loop."""
    spans: list[float] = []

    class CountingModel(NumericModel):
        def advance(self, x: np.ndarray, u: np.ndarray, duration: float) -> np.ndarray:
            spans.append(duration)
            return x.copy()

    predictor = DelayPredictor(CountingModel(PARAMS, DT))
    x = _moving_state()
    predictor.predict_round_trip(x, 2**62 * 1e-9, 1.7e9, [], HOVER)
    predictor.predict(x, 0.0, 1.7e9, [], HOVER)
    predictor.predict(x, -np.inf, np.inf, [], HOVER)
    assert sum(spans) <= 2 * MAX_HORIZON + 1e-9

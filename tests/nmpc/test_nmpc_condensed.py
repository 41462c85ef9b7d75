"""The SQP's single-shooting linearisation: sensitivities and the Gauss-Newton QP of Eq. 6."""

from __future__ import annotations

import numpy as np
import pytest

from cnmpc_fleet.spec.model import NmpcSpec
from cnmpc_node import condensed
from cnmpc_node.condensed import CostMatrices, DenseQp, Rollout, gauss_newton_qp
from cnmpc_node.model import NU, NX, ModelParameters, NumericModel, hover_input

SPEC = NmpcSpec(horizon=8)
N = SPEC.horizon
PARAMS = ModelParameters.from_spec(SPEC)
ROLLOUT = Rollout(PARAMS, SPEC.sampling_time, N)
COST = CostMatrices.from_spec(SPEC)


def _problem(agents: int = 3) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(5)
    x0 = np.zeros((agents, NX))
    x0[:, :3] = rng.uniform(-2, 2, (agents, 3))
    x0[:, 3:6] = rng.uniform(-1, 1, (agents, 3))
    inputs = hover_input(PARAMS) + rng.uniform(-0.2, 0.2, (N, agents, NU))
    refs = np.zeros((N, agents, NX))
    refs[..., :3] = rng.uniform(-2, 2, (agents, 3))
    u_prev = hover_input(PARAMS) + rng.uniform(-0.1, 0.1, (agents, NU))
    return x0, inputs, refs, u_prev


def _cost(x0: np.ndarray, inputs: np.ndarray, refs: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
    """Eq. 6 per agent, written out directly."""
    w = SPEC.weights
    states = NumericModel(PARAMS, SPEC.sampling_time).rollout(x0, inputs)
    e = states[1:] - refs
    before = np.concatenate([u_prev[None], inputs[:-1]])
    du = inputs - before
    dh = inputs - hover_input(PARAMS)
    state = (e**2 * w.state).sum(-1)
    inputs_part = (du**2 * w.input_rate).sum(-1) + (dh**2 * w.input_hover).sum(-1)
    return np.asarray((state + inputs_part).sum(0))


def test_rollout_sensitivities_match_finite_differences() -> None:
    x0, inputs, _, _ = _problem()
    states, G = ROLLOUT(x0, inputs)
    assert np.allclose(states, NumericModel(PARAMS, SPEC.sampling_time).rollout(x0, inputs))
    eps = 1e-6
    for stage, component in [(0, 2), (3, 0), (7, 1)]:
        bumped = inputs.copy()
        bumped[stage, 1, component] += eps
        moved, _ = ROLLOUT(x0, bumped)
        numeric = (moved[1:, 1] - states[1:, 1]).ravel() / eps
        assert np.allclose(G[1][:, NU * stage + component], numeric, atol=1e-5)


def test_gauss_newton_gradient_is_the_cost_gradient_and_the_hessian_is_positive() -> None:
    x0, inputs, refs, u_prev = _problem()
    states, G = ROLLOUT(x0, inputs)
    H, g = gauss_newton_qp(COST, states, G, inputs, refs, u_prev)
    base = _cost(x0, inputs, refs, u_prev)
    eps = 1e-6
    for index in [0, 5, NU * N - 1]:
        bumped = inputs.copy()
        stage, component = divmod(index, NU)
        bumped[stage, :, component] += eps
        numeric = (_cost(x0, bumped, refs, u_prev) - base) / eps
        assert np.allclose(g[:, index], numeric, rtol=1e-4, atol=1e-3)
    assert np.all(np.linalg.eigvalsh(H) > 0)


@pytest.fixture(params=["package", "casadi-plugin"])
def daqp_path(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> str:
    """Run a test on the ``daqp`` package and on CasADi's DAQP plugin (its fallback)."""
    if request.param == "casadi-plugin":
        monkeypatch.setattr(condensed, "daqp", None)
    else:
        assert condensed.daqp is not None, "the daqp package is a dependency: make setup"
    return str(request.param)


def test_dense_qp_solves_a_small_constrained_problem_and_reports_infeasibility(
    daqp_path: str,
) -> None:
    qp = DenseQp(2, 8)
    x = qp.solve(
        np.eye(2), np.zeros(2), np.array([[1.0, 1.0]]), np.array([1.0]), -np.ones(2), np.ones(2)
    )
    assert x is not None and np.allclose(x, [0.5, 0.5])
    assert (
        qp.solve(
            np.eye(2), np.zeros(2), np.array([[1.0, 1.0]]), np.array([5.0]), -np.ones(2), np.ones(2)
        )
        is None
    )


def test_the_daqp_package_and_casadi_s_plugin_agree_on_a_qp_with_soft_rows(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A QP whose start violates some rows (they share the slack) and whose row count is not
    a multiple of the plugin's padding: the same answer either way, and a row count above
    the QP's size is refused."""
    rng = np.random.default_rng(3)
    n, m = 12, 13
    L = rng.normal(size=(n, n))
    H, g = L @ L.T + n * np.eye(n), rng.normal(size=n)
    A, lba = rng.normal(size=(m, n)), rng.normal(size=m)
    soft = (lba > 0.5).astype(float)
    qp = DenseQp(n, 20, (1e6, 1e4))
    package = qp.solve(H, g, A, lba, -np.ones(n), np.ones(n), soft)
    monkeypatch.setattr(condensed, "daqp", None)
    plugin = DenseQp(n, 20, (1e6, 1e4)).solve(H, g, A, lba, -np.ones(n), np.ones(n), soft)
    assert package is not None and plugin is not None
    assert np.max(np.abs(package - plugin)) < 1e-8
    assert np.all(A @ package - lba >= -1e-6 - soft * 1e3)
    with pytest.raises(ValueError, match="21 rows"):
        qp.solve(H, g, np.zeros((21, n)), np.zeros(21), -np.ones(n), np.ones(n))


def _bound_heavy_qp(n: int = 12, m: int = 13) -> tuple[np.ndarray, ...]:
    """A QP whose optimum has many bounds and some rows active, a few rows sharing the slack."""
    rng = np.random.default_rng(11)
    L = rng.normal(size=(n, n))
    H, g = L @ L.T + n * np.eye(n), 40.0 * rng.normal(size=n)
    A, lba = rng.normal(size=(m, n)), rng.normal(size=m) - 1.0
    soft = (lba > 0.3).astype(float)
    return H, g, A, lba, soft


def test_a_qp_grown_row_by_row_has_the_answer_of_all_its_rows_at_once(daqp_path: str) -> None:
    """Rows added after a solve (a repair) give the same answer as the whole QP solved in one
    go, on the package (warm-started) and on the plugin (solved anew); a start forgets the
    rows of the QP before it, and too many rows are refused."""
    H, g, A, lba, soft = _bound_heavy_qp()
    n = H.shape[0]
    low, high = -np.ones(n), np.ones(n)
    whole = DenseQp(n, 20, (1e6, 1e4)).solve(H, g, A, lba, low, high, soft)
    qp = DenseQp(n, 20, (1e6, 1e4))
    qp.start(H, g, low, high)
    qp.add_rows(A[:5], lba[:5], soft[:5])
    first = qp.resolve()
    qp.add_rows(A[5:], lba[5:], soft[5:])
    grown = qp.resolve()
    assert whole is not None and first is not None and grown is not None
    assert np.max(np.abs(grown - whole)) < 1e-8
    assert np.max(np.abs(first - whole)) > 1e-3  # the later rows bind: a real repair
    qp.start(H, g, low, high)
    qp.add_rows(A[:5], lba[:5], soft[:5])
    again = qp.resolve()
    assert again is not None and np.max(np.abs(again - first)) < 1e-8
    with pytest.raises(ValueError, match="21 rows"):
        qp.add_rows(np.zeros((16, n)), np.zeros(16))


def test_a_repair_starts_daqp_from_the_working_set_of_the_solve_before() -> None:
    """The grown QP's second solve needs fewer DAQP iterations than the same QP solved from
    nothing: it starts with the bounds and rows the first solve found active."""
    H, g, A, lba, soft = _bound_heavy_qp()
    n = H.shape[0]
    low, high = -np.ones(n), np.ones(n)
    qp = DenseQp(n, 20, (1e6, 1e4))
    qp.start(H, g, low, high)
    qp.add_rows(A[:5], lba[:5], soft[:5])
    assert qp.resolve() is not None
    qp.add_rows(A[5:], lba[5:], soft[5:])
    assert qp.resolve() is not None
    repaired = qp.iterations
    qp.start(H, g, low, high)
    qp.add_rows(np.concatenate([A[:5], A[5:]]), lba, soft)
    assert qp.resolve() is not None
    assert repaired < qp.iterations, (repaired, qp.iterations)

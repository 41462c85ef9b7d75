"""The agent QPs' repair loop in C (``agentqp.c``) against the same loop in Python."""

from __future__ import annotations

import importlib.metadata

import numpy as np
import pytest

from cnmpc_node import agent_qp, native
from cnmpc_node.plan import Plan
from cnmpc_node.sqp import CorridorSqp
from record_sqp_problems import FILES, SPEC
from test_nmpc_recorded import _solves


def _built() -> None:
    if not native.kernel_path("agentqp").exists():
        pytest.skip("agentqp.c is not built (make build-native builds it, about a second)")


def test_the_compiled_loop_solves_the_busiest_recorded_solves_as_the_python_loop_does() -> None:
    """Dense-grid-7's busiest recorded solves (repairs, second iterations): the same plans to
    the bit, the same DAQP calls, more calls than agent QPs (the repairs ran in C)."""
    _built()
    solves = _solves("dense-grid-7")[1:4]
    compiled = CorridorSqp(SPEC, solves[0]["x0"].shape[0])
    python = CorridorSqp(SPEC, solves[0]["x0"].shape[0])
    assert compiled._compiled_qp is not None
    python._compiled_qp = None
    agent_qps = [0]
    counted = python._agent_qp

    def counting(*args):  # type: ignore[no-untyped-def]
        agent_qps[0] += 1
        return counted(*args)

    python._agent_qp = counting  # type: ignore[method-assign]
    calls = [0]
    dense = python._dense_qp

    def calling():  # type: ignore[no-untyped-def]
        calls[0] += 1
        return dense()

    python._dense_qp = calling  # type: ignore[method-assign]
    for solve in solves:
        answers = []
        for backend in (compiled, python):
            backend.trust_scale[:] = solve["trust"]
            guess = Plan(np.zeros((0,)), solve["guess"])
            result = backend.solve(solve["x0"], solve["refs"], solve["u_prev"], guess, np.inf)
            assert result.plan is not None
            answers.append(result.plan.inputs)
        assert np.array_equal(answers[0], answers[1])
    assert compiled._compiled_qp.calls == calls[0] > agent_qps[0]


def test_the_compiled_loop_is_left_out_without_its_library_or_with_another_daqp(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Its structs are daqp 0.11's: another daqp release, or no library, runs the Python loop."""
    _built()
    assert agent_qp.compiled_agent_qp(60, 10) is not None
    monkeypatch.setattr(native, "_loaded", {})
    monkeypatch.setattr(importlib.metadata, "version", lambda name: "0.12.0")
    assert agent_qp.compiled_agent_qp(60, 10) is None
    assert "agentqp" not in native.loaded()  # the start-up line does not claim it
    monkeypatch.undo()
    monkeypatch.setattr(native, "load_kernel", lambda name: None)
    assert agent_qp.compiled_agent_qp(60, 10) is None
    assert CorridorSqp(SPEC, 2)._compiled_qp is None


def test_a_batch_that_does_not_fit_the_loop_is_refused() -> None:
    _built()
    loop = agent_qp.compiled_agent_qp(6, 4)
    assert loop is not None
    n, rows = 6, 5
    batch = agent_qp.AgentQpBatch(
        H=np.tile(np.eye(n), (1, 1, 1)),
        g=np.zeros((1, n)),
        A=np.zeros((1, rows, n)),
        soft=np.zeros((1, rows)),
        lba=np.zeros((1, rows)),
        real=np.ones((1, rows), dtype=bool),
        active=np.ones((1, rows), dtype=bool),
        lbx=-np.ones((1, n)),
        ubx=np.ones((1, n)),
    )
    with pytest.raises(ValueError, match="5 x 6"):
        loop.solve(batch, 0, (1e6, 1e4), 4)


def _replay(backend: CorridorSqp, solve: dict[str, np.ndarray]) -> tuple[np.ndarray, int]:
    backend.trust_scale[:] = solve["trust"]
    guess = Plan(np.zeros((0,)), solve["guess"])
    result = backend.solve(solve["x0"], solve["refs"], solve["u_prev"], guess, np.inf)
    assert result.plan is not None
    return result.plan.inputs, result.iterations


def _unbuilt_rows_poisoned(backend: CorridorSqp) -> None:
    """Overwrite the corridor rows (which the lazy row kernel does not write) with large
    random numbers, so that checking or taking one of them (rather than building it)
    changes the plan (NaN would not: a NaN row never counts as violated)."""
    rows = backend.assembly.rows
    noise = np.random.default_rng(12)

    def poisoning(*args, **kwargs):  # type: ignore[no-untyped-def]
        A, lba, slack, real = rows(*args, **kwargs)
        assert backend.assembly.normals is not None  # the lazy kernel ran
        A[:, :-10] = 1e3 * noise.standard_normal(A[:, :-10].shape)
        return A, lba, slack, real

    backend.assembly.rows = poisoning  # type: ignore[method-assign]


@pytest.mark.parametrize("name", FILES)
def test_lazy_rows_give_the_plans_of_dense_rows_without_reading_the_rows_left_out(
    name: str,
) -> None:
    """Every recorded solve: the same plans to the bit, the same iterations and DAQP calls,
    though the corridor rows are noise in ``A`` (built only when a QP takes them)."""
    _built()
    solves = _solves(name)
    lazy = CorridorSqp(SPEC, solves[0]["x0"].shape[0])
    dense = CorridorSqp(SPEC, solves[0]["x0"].shape[0])
    assert lazy.lazy_rows and lazy._compiled_qp is not None and dense._compiled_qp is not None
    dense.lazy_rows = False
    _unbuilt_rows_poisoned(lazy)
    for solve in solves:
        lazy_inputs, lazy_iterations = _replay(lazy, solve)
        dense_inputs, dense_iterations = _replay(dense, solve)
        assert np.array_equal(lazy_inputs, dense_inputs)
        assert lazy_iterations == dense_iterations
    assert lazy._compiled_qp.calls == dense._compiled_qp.calls


def _recording(backend: CorridorSqp) -> list[dict[str, np.ndarray]]:
    """Record each agent QP's rows (the batch's, and those the loop's last QP had)."""
    loop, calls = backend._compiled_qp, []
    assert loop is not None
    solve = loop.solve

    def recording(batch, j, *args):  # type: ignore[no-untyped-def]
        du = solve(batch, j, *args)
        rows = batch.A.shape[1]
        inside = loop._inside[:rows].astype(bool)
        calls.append(
            {
                "A": batch.A[j].copy(),
                "added": inside & ~batch.active[j],
                "qp": loop._a[: int(inside.sum()), : loop.n].copy(),
            }
        )
        return du

    loop.solve = recording  # type: ignore[method-assign]
    return calls


def test_the_lazy_loop_builds_the_rows_its_qp_takes_first_and_in_repairs_as_dense_rows() -> None:
    """Dense-grid-7's busiest recorded solves (A's corridor rows noise): every agent QP's
    last DAQP problem holds the dense kernel's rows to the bit, in the dense loop's order,
    and more than a hundred of them were added by repairs."""
    _built()
    solves = _solves("dense-grid-7")
    lazy = CorridorSqp(SPEC, solves[0]["x0"].shape[0])
    dense = CorridorSqp(SPEC, solves[0]["x0"].shape[0])
    dense.lazy_rows = False
    _unbuilt_rows_poisoned(lazy)
    lazy_calls, dense_calls = _recording(lazy), _recording(dense)
    for solve in solves:
        _replay(lazy, solve)
        _replay(dense, solve)
    assert len(lazy_calls) == len(dense_calls)
    added = 0
    for lazy_call, dense_call in zip(lazy_calls, dense_calls, strict=True):
        assert np.array_equal(lazy_call["added"], dense_call["added"])
        assert np.array_equal(lazy_call["qp"], dense_call["qp"])
        assert not np.array_equal(lazy_call["A"][:-10], dense_call["A"][:-10])  # noise in A
        added += int(lazy_call["added"][:-10].sum())
    assert added > 100


def test_the_python_loop_refuses_a_batch_of_lazy_rows() -> None:
    """Its row checks read every row of ``A``, which lazy rows leave unwritten."""
    _built()
    solve = _solves("dense-grid-7")[1]
    backend = CorridorSqp(SPEC, solve["x0"].shape[0])
    compiled = backend._compiled_qp
    assert compiled is not None

    def python_loop(batch, j, *args):  # type: ignore[no-untyped-def]
        assert batch.normals is not None
        backend._compiled_qp = None
        try:
            return backend._agent_qp(batch, j)
        finally:
            backend._compiled_qp = compiled

    compiled.solve = python_loop  # type: ignore[method-assign]
    with pytest.raises(ValueError, match="needs the compiled loop"):
        _replay(backend, solve)


def test_a_batch_of_the_same_arrays_changed_in_place_is_solved_anew() -> None:
    """The loop keeps the addresses of the arrays the batch before passed as they were: a
    new batch of the same arrays with other bounds (changed in place, one of them an array
    the loop had to copy) and a batch with one array replaced give the Python loop's
    answers, not the first one's."""
    _built()
    n, rows = 6, 3
    rng = np.random.default_rng(2)
    root = rng.normal(size=(2, n, n))
    H = root @ root.transpose(0, 2, 1) + n * np.eye(n)
    arrays = {
        "H": H,
        "g": rng.normal(size=(2, n)),
        "A": rng.normal(size=(2, rows, n)),
        "soft": np.zeros((2, rows)),
        "lba": np.full((2, rows), -0.5),
        "real": np.ones((2, rows), dtype=bool),
        "active": np.ones((2, rows), dtype=bool),
        "lbx": np.asfortranarray(-np.ones((2, n))),  # not C-contiguous: copied, never reused
        "ubx": np.ones((2, n)),
    }
    compiled = agent_qp.compiled_agent_qp(n, rows)
    assert compiled is not None
    python = CorridorSqp(SPEC, 2)
    python._compiled_qp = None
    small = python._qp = type(python._qp)(n, rows, (1e6, 1e4))
    assert small is python._qp
    answers = []
    for change in ("none", "bounds in place", "new gradient"):
        if change == "bounds in place":
            arrays["ubx"][:] = 0.05
            arrays["lbx"][:] = -0.05
        elif change == "new gradient":
            arrays = arrays | {"g": -arrays["g"]}
        batch = agent_qp.AgentQpBatch(**arrays)
        for j in range(2):
            got = compiled.solve(batch, j, (1e6, 1e4), 4)
            want = python._agent_qp(batch, j)
            assert got is not None and want is not None
            assert np.allclose(got, want, atol=1e-9)
            answers.append(got)
    assert np.max(np.abs(answers[2])) <= 0.05 + 1e-12 < np.max(np.abs(answers[0]))
    assert not np.allclose(answers[2], answers[4])

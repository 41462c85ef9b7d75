"""The compiled rollouts: found by key, identical to CasADi's VM, and optional."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from cnmpc_fleet.spec.model import NmpcSpec
from cnmpc_node import native
from cnmpc_node.casadi_buffer import BufferedFunction
from cnmpc_node.condensed import Rollout
from cnmpc_node.model import NU, NX, ModelParameters, hover_input

SPEC = NmpcSpec(horizon=native.BUILD_HORIZONS[0])
PARAMS = ModelParameters.from_spec(SPEC)


def test_without_a_built_library_the_solver_functions_run_in_casadi(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.setattr(native, "CACHE", tmp_path)
    for f in native.solver_functions(SPEC.horizon):
        assert not native.is_built(f)
        assert native.load(f) is f


def test_the_key_changes_with_the_model_and_the_horizon() -> None:
    base = Rollout(PARAMS, SPEC.sampling_time, SPEC.horizon).per_agent
    slower = dataclasses.replace(PARAMS, roll_time_constant=2 * PARAMS.roll_time_constant)
    other_model = Rollout(slower, SPEC.sampling_time, SPEC.horizon).per_agent
    other_horizon = Rollout(PARAMS, SPEC.sampling_time, SPEC.horizon + 1).per_agent
    paths = {native.library_path(f) for f in (base, other_model, other_horizon)}
    assert len(paths) == 3
    assert native.library_path(base) == native.library_path(
        Rollout(PARAMS, SPEC.sampling_time, SPEC.horizon).per_agent
    )


@pytest.mark.parametrize("which", [0, 1, 2])
def test_a_built_library_gives_the_same_bits_as_casadi(which: int) -> None:
    f = native.solver_functions(SPEC.horizon)[which]
    if not native.is_built(f):
        pytest.skip(f"{f.name()} is not built (make build-native builds it, seconds)")
    agents = 3
    rng = np.random.default_rng(2)
    x0 = rng.uniform(-1.0, 1.0, (agents, NX))
    steps = f.size_in(1)[1]  # the control thread's rollout spans two horizons
    inputs = hover_input(PARAMS) + rng.uniform(-0.3, 0.3, (steps, agents, NU))
    arguments = (x0.ravel(), inputs.transpose(1, 0, 2).ravel())
    compiled = BufferedFunction(native.load(f).map(agents))
    casadi = BufferedFunction(f.map(agents))
    for got, expected in zip(compiled(*arguments), casadi(*arguments), strict=True):
        assert np.array_equal(got, expected)


def test_load_records_which_path_each_function_took(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.setattr(native, "CACHE", tmp_path)
    f = native.solver_functions(SPEC.horizon)[1]  # (building the Rollout loads the other)
    monkeypatch.setattr(native, "_loaded", {})
    assert native.path_taken(native.loaded()) == "none"
    native.load(f)
    assert native.loaded() == {f.name(): False}
    assert native.path_taken(native.loaded()) == "fallback"


def test_the_path_taken_and_its_log_line() -> None:
    cache = Path("/opt/lib")
    assert native.path_taken({"a": True, "b": True}) == "compiled"
    assert native.path_taken({"a": True, "b": False}) == "mixed"
    assert native.path_taken({"a": False}) == "fallback"
    line = native.summary({"rollout_20": True, "rollout_jacobians_20": False}, cache)
    assert line.startswith("mixed; compiled from /opt/lib: rollout_20; in CasADi's VM or numpy")
    assert line.endswith(": rollout_jacobians_20")
    assert (
        native.summary({"rollout_20": True}, cache)
        == "compiled; compiled from /opt/lib: rollout_20"
    )


def test_without_a_compiler_the_build_succeeds_unless_required(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr(native, "CACHE", tmp_path)
    monkeypatch.setattr(native, "COMPILER", "no-such-cc-cnmpc")
    assert native.main([]) == 0
    assert native.main(["--require"]) == 1
    assert "no no-such-cc-cnmpc" in capsys.readouterr().out
    assert not list(tmp_path.iterdir())


def test_the_image_builds_them_where_its_pods_look() -> None:
    """The Dockerfile's builder compiles into the directory the final stage's pods read."""
    dockerfile = (Path(__file__).resolve().parents[2] / "Dockerfile").read_text()
    stages = dockerfile.split("\nFROM ")
    builder = next(stage for stage in stages if stage.startswith("base AS builder"))
    final = stages[-1]
    setting = f"CNMPC_FLEET_NATIVE_CACHE={native.IMAGE_CACHE}"
    assert setting in builder and setting in final
    assert "python -m cnmpc_node.native --require" in builder
    assert builder.index("pip install --no-compile --no-deps .") < builder.index(
        "cnmpc_node.native --require"
    )
    assert final.startswith("base\n") and "COPY --from=builder /opt/venv /opt/venv" in final
    assert native.IMAGE_CACHE.startswith("/opt/venv/")


def test_a_controller_whose_horizon_was_not_built_solves_in_the_fallback(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A Fleet with another horizon than :data:`native.BUILD_HORIZONS` (also in the image):
    nothing compiled matches its functions, so it says ``fallback`` and still controls."""
    from cnmpc_node.controller import CnmpcController

    horizon = 13
    assert horizon not in native.BUILD_HORIZONS
    monkeypatch.setattr(native, "_loaded", {})
    controller = CnmpcController(NmpcSpec(horizon=horizon), (1, 2))  # warms up: one solve
    expected = {f"rollout_jacobians_{horizon}", f"rollout_{horizon}", f"rollout_{2 * horizon}"}
    # The kernels fit any horizon: built or not by gcc alone
    kernels = {name: native.kernel_path(name).exists() for name in native.KERNELS}
    assert native.loaded() == dict.fromkeys(expected, False) | kernels
    assert native.path_taken(native.loaded()) == ("mixed" if any(kernels.values()) else "fallback")
    x0 = np.zeros((2, NX))
    x0[:, 0], x0[:, 2] = (0.0, 2.0), 1.0
    refs = x0.copy()
    refs[:, 1] = 1.0
    solution = controller.solver.solve(x0, refs, np.tile(hover_input(PARAMS), (2, 1)))
    assert solution.success, solution.status

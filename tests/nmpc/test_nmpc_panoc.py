"""The PANOC baseline: skipped in one line without cargo, cached per problem, and (when a
build is cached, never built here) a real solve of the paper's penalty problem."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from cnmpc_fleet.spec.model import NmpcSpec
from cnmpc_node import daqp_build, panoc
from cnmpc_node.bench_solver import prepare_panoc
from cnmpc_node.model import NX, ModelParameters, NumericModel, hover_input
from cnmpc_node.panoc_prebuild import TEST_AGENTS, TEST_HORIZON
from cnmpc_node.plan import hover_guess

SMALL = NmpcSpec(horizon=TEST_HORIZON)  # the size `make build` builds (panoc_prebuild)


def test_without_cargo_panoc_is_skipped_with_one_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("PATH", str(tmp_path))
    monkeypatch.setattr(panoc, "CACHE", tmp_path / "cache")
    said: list[str] = []
    assert prepare_panoc({(2, 8)}, said.append) == set()
    assert len(said) == 1 and "cargo" in said[0] and "\n" not in said[0]
    assert not (tmp_path / "cache").exists()  # nothing generated or built


def test_the_cache_key_follows_everything_compiled_in() -> None:
    key = panoc.problem_key(SMALL, 2)
    assert key == panoc.problem_key(NmpcSpec(horizon=8), 2)
    assert key != panoc.problem_key(SMALL, 3)
    assert key != panoc.problem_key(NmpcSpec(horizon=8, r_safe=0.9), 2)
    # the measuring budget of a benchmark is not compiled in (OpEn's cap is TIME_CAP)
    assert key == panoc.problem_key(NmpcSpec(horizon=8, time_budget=1.0), 2)
    assert panoc.library_path(SMALL, 2).parent.parent == panoc.CACHE


def test_the_cpu_target_is_part_of_the_key_and_of_the_build() -> None:
    baseline = panoc.problem_key(SMALL, 2)
    assert panoc.problem_key(SMALL, 2, None) == baseline  # builds before targets stay valid
    assert panoc.problem_key(SMALL, 2, "x86-64-v3") != baseline
    env = panoc.build_environment("x86-64-v3")
    assert env["RUSTFLAGS"] == "-C target-cpu=x86-64-v3"
    assert env["CFLAGS"] == "-march=x86-64-v3"  # the cc crate's CasADi C code too
    assert env["CARGO_TARGET_DIR"] != panoc.build_environment(None)["CARGO_TARGET_DIR"]
    assert panoc.build_environment(None).get("RUSTFLAGS") == os.environ.get("RUSTFLAGS")


def test_panoc_gets_the_target_the_tuned_daqp_gets(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(daqp_build, "unsupported", lambda *_: None)
    assert panoc.cpu_target() == daqp_build.FLAGS.removeprefix("-march=")
    monkeypatch.setattr(daqp_build, "unsupported", lambda *_: "the CPU lacks avx2")
    assert panoc.cpu_target() is None
    assert panoc.solver_name(SMALL, 2) == panoc.problem_key(SMALL, 2)
    assert panoc.build_targets()["panoc"] == "x86-64"


def test_the_installed_daqp_target_is_read_from_its_marker(tmp_path: Path) -> None:
    marker = tmp_path / "daqp-build.txt"
    assert daqp_build.installed_target(marker) == "x86-64"  # the PyPI wheel
    marker.write_text(f"0.7.2 {daqp_build.FLAGS}\n")
    assert daqp_build.installed_target(marker) == "x86-64-v3"


@pytest.mark.skipif(
    not panoc.is_built(SMALL, TEST_AGENTS), reason="panoc for 2 agents, N=8 not built (make build)"
)
def test_a_built_panoc_swaps_two_agents_within_its_penalty() -> None:
    backend = panoc.PanocBackend(SMALL, 2)
    model = NumericModel(ModelParameters.from_spec(SMALL), SMALL.sampling_time)
    x0 = np.zeros((2, NX))
    x0[:, :3] = [[-1.5, 0.05, 1.5], [1.5, 0.0, 1.5]]
    refs = np.zeros((8, 2, NX))
    refs[:, 0, :3] = [1.5, 0.0, 1.5]
    refs[:, 1, :3] = [-1.5, 0.0, 1.5]
    u_prev = np.tile(hover_input(model.params), (2, 1))
    result = backend.solve(x0, refs, u_prev, hover_guess(model, x0, 8), float("inf"))
    assert result.success and result.plan is not None
    assert np.all(np.isfinite(result.plan.inputs))
    moved = result.plan.states[-1, :, 0] - x0[:, 0]
    assert moved[0] > 0.3 and moved[1] < -0.3  # towards the goals
    gap = np.linalg.norm(result.plan.states[:, 0, :3] - result.plan.states[:, 1, :3], axis=1)
    assert np.min(gap) >= SMALL.r_safe - 0.05  # soft: the penalty may cut a little

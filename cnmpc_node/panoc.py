"""The paper's own solver as a benchmark baseline: PANOC through Optimization Engine.

The paper solves Eq. 6-8 with PANOC (Optimization Engine, OpEn). ``opengen`` (PyPI)
generates a Rust solver from CasADi expressions and ``cargo`` builds it with the
``optimization_engine`` crate from crates.io. The problem is the project's exact one, set up
the paper's way:

* single shooting over the inputs (3 per agent and stage), the same RK4 model, the cost of
  Eq. 6 with the same weights and the stage references as parameters;
* the input box as PANOC's constraint set ``U`` (a projection);
* the pairwise 3D rows of the exact form (``|d_k|^2 >= R^2`` and the chord rows
  ``d_k . d_k+1 >= R^2``, :func:`cnmpc_node.ocp.collision_rows`) as the penalty-method
  constraint ``F2(u) = max(0, R^2 - row) = 0``, the paper's ``[.]_+`` form of Eq. 7.

The penalty makes safety soft: a non-converged or loosely converged solve may cut a
corner, which is what the benchmark measures. Settings are the ones the notes measured to
work best: tolerance 1e-3, initial penalty 1000, the default ``timeBudget`` (80 ms) as OpEn's
own time cap.

A build takes minutes (code generation plus ``cargo build --release``), so it is an
explicit step (:func:`ensure_built`, run by ``fleet bench solver`` when ``panoc`` is asked
for), never a test's: it is cached per problem under ``~/.cache/cnmpc-fleet/panoc/`` and
the crates' build directory is shared between sizes. The solver is called in-process
through OpEn's C bindings with ctypes.

It is compiled for the same CPU target as ``sqp-corridor``'s QP solver
(:mod:`cnmpc_node.daqp_build`: x86-64-v3 where the machine runs it, else the x86-64
baseline), both its Rust (``-C target-cpu``) and the CasADi C code the ``cc`` crate compiles
(``CFLAGS``), so the benchmark compares the two solvers with the same vector instructions.
"""

from __future__ import annotations

import ctypes
import hashlib
import json
import os
import shutil
import subprocess
import time
from pathlib import Path
from typing import Any

import numpy as np

from cnmpc_fleet.spec.model import NmpcSpec
from cnmpc_fleet.spec.parse import spec_to_dict
from cnmpc_node import daqp_build
from cnmpc_node.model import NU, NX, FloatArray, ModelParameters, NumericModel
from cnmpc_node.plan import BackendResult, Plan

CACHE = Path(os.environ.get("CNMPC_FLEET_PANOC_CACHE", Path.home() / ".cache/cnmpc-fleet/panoc"))
"""Where built solvers live, one folder per problem; never inside the repository."""
OPEN_CRATE = "0.12.0"
"""The ``optimization_engine`` crate version the generated solver builds against."""
TOLERANCE = 1e-3
INITIAL_PENALTY = 1000.0
DELTA_TOLERANCE = 1e-4
"""Largest ``|F2|`` [m^2] at which the penalty loop stops."""
TIME_CAP = NmpcSpec().time_budget
"""OpEn's own time cap [s], compiled in: the default ``timeBudget``, the paper's real-time
use (a benchmark that gives the other solvers a longer measuring budget does not change it)."""
_MESSAGE = 1024


class PanocUnavailableError(RuntimeError):
    """PANOC cannot be built or loaded here (the message says why, in one line)."""


def cargo_missing() -> str | None:
    """Return why PANOC cannot be built (no cargo, no opengen), or None when it can."""
    if shutil.which("cargo") is None:
        return "panoc skipped: cargo is not installed (Optimization Engine builds with it)"
    try:
        import opengen  # noqa: F401
    except ImportError:
        return "panoc skipped: the opengen package is not installed (pip install opengen)"
    return None


def cpu_target() -> str | None:
    """Return the ``-march`` target the build shares with the tuned DAQP build, or None.

    None means the x86-64 baseline: on a CPU without x86-64-v3 or without a C compiler, where
    :mod:`cnmpc_node.daqp_build` keeps the baseline wheel as well.
    """
    reason = daqp_build.unsupported_here()
    return None if reason else daqp_build.FLAGS.removeprefix("-march=")


def build_targets() -> dict[str, str]:
    """Return the CPU target of each compiled solver part a benchmark compares (its record)."""
    return {"daqp": daqp_build.installed_target(), "panoc": cpu_target() or "x86-64"}


def build_environment(target: str | None) -> dict[str, str]:
    """Return cargo's environment for a build for ``target`` (None: the baseline).

    Each target has its own cargo target directory, so builds for two targets never
    invalidate each other's compiled crates.
    """
    env = {**os.environ, "CARGO_TARGET_DIR": str(CACHE / "target")}
    if target is not None:
        env["CARGO_TARGET_DIR"] = str(CACHE / f"target-{target}")
        env["RUSTFLAGS"] = f"-C target-cpu={target}"
        env["CFLAGS"] = f"-march={target}"
    return env


def problem_key(spec: NmpcSpec, agents: int, target: str | None = None) -> str:
    """Return the cache key of one problem: everything compiled into the solver.

    ``target`` is the CPU target (:func:`cpu_target`); the baseline's key has no such field,
    so solvers built before targets existed stay valid.
    """
    fields = spec_to_dict(spec)
    compiled: dict[str, Any] = {k: fields[k] for k in ("horizon", "samplingTime", "rSafe")}
    compiled["timeBudget"] = TIME_CAP
    if target is not None:
        compiled["cpuTarget"] = target
    compiled.update(
        agents=agents,
        weights=fields["weights"],
        inputBounds=fields["inputBounds"],
        model=fields["model"],
        settings=[TOLERANCE, INITIAL_PENALTY, DELTA_TOLERANCE, OPEN_CRATE],
    )
    digest = hashlib.sha256(json.dumps(compiled, sort_keys=True).encode()).hexdigest()[:10]
    return f"cnmpc_panoc_{agents}_{spec.horizon}_{digest}"


def solver_name(spec: NmpcSpec, agents: int) -> str:
    """Return the name of this problem's solver on this machine (its CPU target included)."""
    return problem_key(spec, agents, cpu_target())


def library_path(spec: NmpcSpec, agents: int) -> Path:
    """Return where the built shared library of this problem is (or will be) cached."""
    name = solver_name(spec, agents)
    return CACHE / name / f"lib{name}.so"


def is_built(spec: NmpcSpec, agents: int) -> bool:
    return library_path(spec, agents).is_file()


def _problem(spec: NmpcSpec, agents: int) -> tuple[Any, Any, Any, Any, Any]:
    """Return the CasADi symbols (u, p), cost, F2 and the input box of the paper's problem."""
    import casadi as ca

    from cnmpc_node.model import hover_input, rk4_step
    from cnmpc_node.ocp import OcpLayout, _stage_cost, collision_rows, input_bounds
    from cnmpc_node.separation import between_sample_margin, pair_indices

    N = spec.horizon
    layout = OcpLayout(agents, N, pair_indices(agents))
    params = ModelParameters.from_spec(spec)
    F = rk4_step(params, spec.sampling_time).map(agents)
    u = ca.SX.sym("u", N * agents * NU)
    p = ca.SX.sym("p", layout.n_p)
    x = ca.reshape(p[: agents * NX], NX, agents)
    u_before = ca.reshape(p[agents * NX : agents * (NX + NU)], NU, agents)
    refs = p[agents * (NX + NU) :]
    u_hover = hover_input(params)
    cost = ca.SX(0)
    positions = [x[0:3, :]]
    for k in range(N):
        uk = ca.reshape(u[k * agents * NU : (k + 1) * agents * NU], NU, agents)
        x = F(x, uk)
        positions.append(x[0:3, :])
        ref = ca.reshape(refs[k * agents * NX : (k + 1) * agents * NX], NX, agents)
        for a in range(agents):
            cost += _stage_cost(x[:, a], ref[:, a], uk[:, a], u_before[:, a], spec, u_hover)
        u_before = uk
    R = spec.r_safe + between_sample_margin(spec)
    rows = ca.vertcat(*collision_rows(layout, positions, R))
    f2 = ca.fmax(0, -rows)
    lower, upper = input_bounds(spec)
    return u, p, cost, f2, (np.tile(lower, N * agents), np.tile(upper, N * agents))


def _stub_preconditioning(target: Path, meta: Any, n2: int, n_u: int, n_p: int) -> None:
    """Replace OpEn's preconditioning C code by trivial functions of the same signatures.

    With preconditioning off they are never called, yet opengen generates them from the
    full Jacobians (megabytes of C at 7+ agents) and the build compiles them at -O3.
    """
    import casadi as ca

    u = ca.SX.sym("u", n_u)
    p = ca.SX.sym("p", n_p)
    theta = ca.SX.sym("theta", n_p + 1 + n2)
    generator = ca.CodeGenerator("auto_preconditioning_functions.c")
    generator.add(ca.Function(meta.w_cost_function_name, [u, p], [ca.SX(1)]))
    generator.add(ca.Function(meta.w_f1_function_name, [u, p], [ca.SX(0)]))
    generator.add(ca.Function(meta.w_f2_function_name, [u, p], [ca.SX.ones(n2)]))
    generator.add(ca.Function(meta.initial_penalty_function_name, [u, theta], [ca.SX(1)]))
    code = generator.dump()
    for helper in ("casadi_sq", "casadi_fmax", "casadi_fmin", "casadi_sign"):
        code = code.replace(f"casadi_real {helper}", f"static casadi_real {helper}")
    (target / "auto_preconditioning_functions.c").write_text(code)


def ensure_built(spec: NmpcSpec, agents: int, log: Path | None = None) -> Path:
    """Generate and build the solver of this problem unless cached; return the library.

    Raises :class:`PanocUnavailableError` with one line when cargo or opengen is missing or the
    build fails (its output is in ``log``).
    """
    library = library_path(spec, agents)
    if library.is_file():
        return library
    missing = cargo_missing()
    if missing:
        raise PanocUnavailableError(missing)
    import opengen as og

    name = solver_name(spec, agents)
    folder = library.parent
    folder.mkdir(parents=True, exist_ok=True)
    u, p, cost, f2, (lower, upper) = _problem(spec, agents)
    problem = (
        og.builder.Problem(u, p, cost)
        .with_penalty_constraints(f2)
        .with_constraints(og.constraints.Rectangle(list(lower), list(upper)))
    )
    meta = og.config.OptimizerMeta().with_optimizer_name(name)
    build = (
        og.config.BuildConfiguration()
        .with_build_directory(str(folder / "generated"))
        .with_build_mode("release")
        .with_open_version(OPEN_CRATE)
        .with_build_c_bindings()
    )
    solver = (
        og.config.SolverConfiguration()
        .with_tolerance(TOLERANCE)
        .with_initial_tolerance(TOLERANCE)
        .with_initial_penalty(INITIAL_PENALTY)
        .with_delta_tolerance(DELTA_TOLERANCE)
        .with_max_duration_micros(int(TIME_CAP * 1e6))
        .with_preconditioning(False)
    )
    og.builder.OpEnOptimizerBuilder(problem, meta, build, solver).with_generate_not_build_flag(
        True
    ).with_verbosity_level(0).build()
    project = folder / "generated" / name
    extern = project / f"icasadi_{name}" / "extern"
    _stub_preconditioning(extern, meta, int(f2.numel()), int(u.numel()), int(p.numel()))
    env = build_environment(cpu_target())
    target = Path(env["CARGO_TARGET_DIR"])
    with open(log or folder / "build.log", "w") as out:
        done = subprocess.run(
            ["nice", "-n", "10", "cargo", "build", "--release"],
            cwd=project,
            env=env,
            stdout=out,
            stderr=subprocess.STDOUT,
            check=False,
        )
    built = target / "release" / f"lib{name}.so"
    if done.returncode != 0 or not built.is_file():
        raise PanocUnavailableError(f"panoc build failed (rc {done.returncode}): see {out.name}")
    shutil.copyfile(built, library)
    return library


class _Status(ctypes.Structure):
    _fields_ = [
        ("exit_status", ctypes.c_int),
        ("error_code", ctypes.c_int),
        ("error_message", ctypes.c_char * _MESSAGE),
        ("num_outer_iterations", ctypes.c_ulong),
        ("num_inner_iterations", ctypes.c_ulong),
        ("last_problem_norm_fpr", ctypes.c_double),
        ("solve_time_ns", ctypes.c_ulonglong),
        ("penalty", ctypes.c_double),
        ("delta_y_norm_over_c", ctypes.c_double),
        ("f2_norm", ctypes.c_double),
        ("cost", ctypes.c_double),
        ("lagrange", ctypes.c_void_p),
    ]


EXIT_STATUS = ("converged", "iterations", "out-of-time", "cost", "not-finite")


class PanocBackend:
    """A built PANOC solver of one (spec, agents), called through its C interface.

    Its answer is used as PANOC returns it when it converged or ran out of time or
    iterations with finite inputs (the paper's real-time use); the penalty makes safety
    soft, which the benchmark's separation column shows.
    """

    def __init__(self, spec: NmpcSpec, agents: int) -> None:
        library = library_path(spec, agents)
        if not library.is_file():
            raise PanocUnavailableError(
                f"panoc is not built for {agents} agents, horizon {spec.horizon}: "
                "fleet bench solver builds it first"
            )
        name = solver_name(spec, agents)
        self._lib = ctypes.CDLL(str(library))
        new = getattr(self._lib, f"{name}_new")
        new.restype = ctypes.c_void_p
        self._solve = getattr(self._lib, f"{name}_solve")
        self._solve.restype = _Status
        pointer = ctypes.POINTER(ctypes.c_double)
        self._solve.argtypes = [ctypes.c_void_p, pointer, pointer, pointer, pointer]
        self._cache = new()
        self.agents = agents
        self.N = spec.horizon
        self.model = NumericModel(ModelParameters.from_spec(spec), spec.sampling_time)

    def solve(
        self, x0: FloatArray, refs: FloatArray, u_prev: FloatArray, guess: Plan, deadline: float
    ) -> BackendResult:
        """Solve from the guess's inputs; OpEn's own time cap is the spec's budget."""
        if deadline - time.perf_counter() <= 0.0:
            return BackendResult(None, 0, "deadline", False)
        u = np.ascontiguousarray(guess.inputs, dtype=float).ravel().copy()
        p = np.ascontiguousarray(np.concatenate([x0.ravel(), u_prev.ravel(), refs.ravel()]))
        pointer = ctypes.POINTER(ctypes.c_double)
        status = self._solve(
            self._cache, u.ctypes.data_as(pointer), p.ctypes.data_as(pointer), None, None
        )
        exit_name = EXIT_STATUS[status.exit_status] if status.exit_status < 5 else "unknown"
        iterations = int(status.num_inner_iterations)
        if status.error_code != 0 or exit_name in ("cost", "not-finite", "unknown"):
            return BackendResult(None, iterations, f"panoc:{exit_name}", False)
        if not np.all(np.isfinite(u)):
            return BackendResult(None, iterations, "panoc:not-finite", False)
        inputs = u.reshape(self.N, self.agents, NU)
        states = self.model.rollout(x0, inputs)
        label = "converged" if exit_name == "converged" else f"not-converged:{exit_name}"
        return BackendResult(Plan(states, inputs), iterations, label, True)

    def forget(self) -> None:
        """Nothing to forget: the warm start is the shifted plan's inputs."""

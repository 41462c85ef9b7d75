"""Compiled C versions of the solver's hot CasADi functions, built as a setup step.

``sqp-corridor`` rolls every agent out through the RK4 model several times per iteration,
once with the step Jacobians. CasADi's virtual machine evaluates those expression graphs in
about 0.24 ms (Jacobians) and 0.11 ms (plain rollout) at 7 agents; the same graphs as C
compiled by gcc take 0.036 and 0.023 ms, with bit-identical results (no ``-march`` or fast-math
flags, so gcc emits the same IEEE operations in the same order).

Compiling takes seconds, so it never happens while a controller runs or inside a test: ``make
build-native`` (part of ``make setup``) runs :func:`main`, which builds the functions of the
default model at the shipped horizons into :data:`CACHE`. At run time :func:`load` only looks
for a library whose key matches the function (a hash of its serialised expression graph, the
CasADi version and the compiler flags) and falls back to the virtual machine when there is
none: a changed model or horizon, or a machine without gcc, is slower but not wrong.

The same build compiles the hand-written kernels of :data:`KERNELS` (``condense.c``: each SQP
iteration's QP assembly, corridor rows, planes and safety check, :mod:`cnmpc_node.assembly`),
keyed by their source and flags; :func:`load_kernel` returns None without one, and the solver
does that work in numpy.

The container image builds them the same way in its builder stage (``--require``: an image
without them fails to build) into :data:`IMAGE_CACHE`, which its ``CNMPC_FLEET_NATIVE_CACHE``
names, so every CNMPC pod evaluates them compiled. A controller tells which path it took
(:func:`summary`) in its start-up log and in its ``cnmpc_compiled_rollouts`` metric.
"""

from __future__ import annotations

import argparse
import ctypes
import fcntl
import functools
import hashlib
import os
import shutil
import subprocess
import tempfile
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import casadi as ca

CACHE = Path(os.environ.get("CNMPC_FLEET_NATIVE_CACHE", Path.home() / ".cache/cnmpc-fleet/native"))
"""Where the compiled libraries live, one per function and key."""
COMPILER = "gcc"
FLAGS = ("-O2", "-shared", "-fPIC")
BUILD_HORIZONS = (20, 40)
"""Horizons :func:`main` builds for the default model: the default and the scale sweep's."""
KERNELS = ("condense", "agentqp")
"""Hand-written C next to this module (``<name>.c``), built and found like the functions."""
KERNEL_FLAGS = ("-O3", "-funroll-loops", "-shared", "-fPIC")
"""No ``-march``: the image's libraries run on any x86-64 node. -O3 vectorises the kernels'
inner loops (SSE2); unrolling them made the QP assembly's call 0.15 instead of 0.19 ms at 7
agents (-O2: 0.25)."""
IMAGE_CACHE = "/opt/venv/share/cnmpc-fleet/native"
"""Where the Dockerfile builds them (inside the venv it copies into the final image)."""

_loaded: dict[str, bool] = {}
"""Every function :func:`load` was asked for in this process: name -> compiled."""


def library_path(f: ca.Function) -> Path:
    """Return where the compiled ``f`` lives: its name and a key of everything it depends on."""
    key = hashlib.sha256()
    for part in (f.serialize(), ca.CasadiMeta.version(), COMPILER, *FLAGS):
        key.update(part.encode())
    return CACHE / f"{f.name()}-{key.hexdigest()[:16]}.so"


def load(f: ca.Function) -> ca.Function:
    """Return the compiled ``f`` when it was built, else ``f`` itself (the virtual machine)."""
    path = library_path(f)
    compiled = path.exists()
    _loaded[f.name()] = compiled
    if not compiled:
        return f
    return ca.external(f.name(), str(path))


def loaded() -> dict[str, bool]:
    """What :func:`load` returned so far in this process: function name -> compiled."""
    return dict(_loaded)


def path_taken(functions: Mapping[str, bool]) -> str:
    """``compiled`` when every function loaded was compiled, ``fallback`` when none was,
    ``mixed`` in between, ``none`` before any was loaded."""
    if not functions:
        return "none"
    if all(functions.values()):
        return "compiled"
    return "mixed" if any(functions.values()) else "fallback"


def summary(functions: Mapping[str, bool], cache: Path) -> str:
    """One log line: the path taken, and which functions ran where."""
    compiled = sorted(name for name, built in functions.items() if built)
    fallback = sorted(name for name, built in functions.items() if not built)
    parts = [path_taken(functions)]
    if compiled:
        parts.append(f"compiled from {cache}: {', '.join(compiled)}")
    if fallback:
        parts.append(
            f"in CasADi's VM or numpy (no matching library in {cache}): {', '.join(fallback)}"
        )
    return "; ".join(parts)


def kernel_path(name: str) -> Path:
    """Return where the compiled kernel ``name`` lives: a key of its source and flags."""
    key = hashlib.sha256(Path(__file__).with_name(f"{name}.c").read_bytes())
    for part in (COMPILER, *KERNEL_FLAGS):
        key.update(part.encode())
    return CACHE / f"{name}-{key.hexdigest()[:16]}.so"


def load_kernel(name: str) -> ctypes.CDLL | None:
    """Return the compiled kernel ``name``, or None when it was not built (the caller
    falls back to numpy)."""
    try:
        path = kernel_path(name)
        library = ctypes.CDLL(str(path)) if path.exists() else None
    except OSError:  # no source next to the module, or a library this machine cannot load
        library = None
    _loaded[name] = library is not None
    return library


def build_kernel(name: str) -> Path:
    """Compile the kernel ``name`` and move the library into the cache atomically."""
    path = kernel_path(name)
    if path.exists():
        return path
    CACHE.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="cnmpc-native-") as work:
        library = Path(work) / path.name
        source = Path(__file__).with_name(f"{name}.c")
        _compile([COMPILER, *KERNEL_FLAGS, str(source), "-o", str(library)], library, path)
    return path


def _compile(command: list[str], library: Path, path: Path) -> None:
    """Run the compiler (which writes ``library``) and move the library to ``path`` in the
    cache atomically, so a concurrent loader never sees half a file."""
    subprocess.run(command, check=True, capture_output=True, text=True)
    staged = path.with_suffix(f".{os.getpid()}.tmp")
    shutil.copyfile(library, staged)
    staged.replace(path)


def is_built(f: ca.Function) -> bool:
    """Tell whether :func:`load` would return the compiled ``f``."""
    return library_path(f).exists()


def build(f: ca.Function) -> Path:
    """Generate C for ``f``, compile it, and move the library into the cache atomically."""
    path = library_path(f)
    if path.exists():
        return path
    CACHE.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="cnmpc-native-") as work:
        source = Path(work) / f"{f.name()}.c"
        library = Path(work) / path.name
        generator = ca.CodeGenerator(source.name, {"with_header": False})
        generator.add(f)
        generator.generate(f"{work}/")
        _compile([COMPILER, *FLAGS, str(source), "-o", str(library), "-lm"], library, path)
    return path


def solver_functions(horizon: int) -> list[ca.Function]:
    """Return the functions a controller evaluates most, for the default model.

    The solver's rollout with step Jacobians and its plain N-step rollout, and the control
    thread's 2N-step rollout (the flown plan: the answer and its stopping tail)."""
    from cnmpc_fleet.spec.model import NmpcSpec
    from cnmpc_node.condensed import Rollout
    from cnmpc_node.model import ModelParameters, NumericModel

    spec = NmpcSpec(horizon=horizon)
    params = ModelParameters.from_spec(spec)
    model = NumericModel(params, spec.sampling_time)
    return [
        Rollout(params, spec.sampling_time, horizon).per_agent,
        model.horizon_rollout(horizon),
        model.horizon_rollout(2 * horizon),
    ]


def main(argv: Sequence[str] | None = None) -> int:
    """Build the solver's functions at :data:`BUILD_HORIZONS`, under a lock in the cache.

    Without a compiler, or when it fails, this says so and succeeds (the solver falls back),
    unless ``--require`` is given (the image build: a pod image must not fall back).
    """
    parser = argparse.ArgumentParser(prog="python -m cnmpc_node.native")
    parser.add_argument(
        "--require", action="store_true", help="fail (exit 1) when the functions cannot be built"
    )
    args = parser.parse_args(argv)
    failed = 1 if args.require else 0
    if shutil.which(COMPILER) is None:
        print(
            f"[native] no {COMPILER}: sqp-corridor runs its rollouts in CasADi's VM and"
            " assembles its QPs in numpy, slower"
        )
        return failed
    CACHE.mkdir(parents=True, exist_ok=True)
    with open(CACHE / ".build.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        keyed = {library_path(f): f for h in BUILD_HORIZONS for f in solver_functions(h)}
        functions = list(keyed.values())
        jobs: list[tuple[str, Callable[[], Path]]] = [
            (f.name(), functools.partial(build, f)) for f in functions if not is_built(f)
        ]
        jobs += [
            (f"{name}.c", functools.partial(build_kernel, name))
            for name in KERNELS
            if not kernel_path(name).exists()
        ]
        for label, job in jobs:
            print(f"[native] compiling {label} with {COMPILER}")
            try:
                job()
            except subprocess.CalledProcessError as error:
                print(f"[native] {COMPILER} failed on {label}: {error.stderr.strip()}")
                return failed
    print(f"[native] {len(functions)} solver functions and {len(KERNELS)} kernels in {CACHE}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Rebuild DAQP from its source for AVX2 and FMA, as a setup step (``make build-daqp``).

``sqp-corridor`` spends 40-65 % of its slowest solves in DAQP (issue 12, fifth session: the
p95 solves of the shipped 7-agent files, lockstep). The daqp wheel on PyPI is compiled for the
x86-64 baseline (SSE2 only), and most of a QP's time there is dense arithmetic that gcc
vectorises once it may use AVX2 and FMA: DAQP's setup (the Cholesky factor of H and
``A R^-1``, about 0.9 us per row at 61 variables) and its iterations. Built from the same
sdist with ``-march=x86-64-v3`` (every x86-64 CPU since Haswell and Zen), the recorded QPs of
the 7-agent files took 0.57-0.66 of the wheel's time in one process (the same QPs, the best
of five passes), the same as ``-march=native`` on this machine's AVX-512 CPU; rebuilt without
the flag, 0.98. The answers agree to rounding (FMA rounds once where SSE2 rounds twice).

It only ever changes speed: on a CPU without AVX2, without a C compiler, or when the build
fails (offline, say), the wheel stays and one line says why. :data:`MARKER` records what was
built, so a second run is a no-op in well under a second. The container image runs this in its
builder stage (``--require``: an image without the tuned build fails to build), so every CNMPC
pod on a CPU that runs x86-64-v3 solves its QPs with it; on an older node the controller leaves
it unloaded and uses CasADi's DAQP plugin (:func:`tuned_build_runs_here`). Standard library
only: the Dockerfile runs this file before the project is installed.
"""

from __future__ import annotations

import argparse
import importlib.metadata
import os
import platform
import shutil
import subprocess
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

FLAGS = "-march=x86-64-v3"
"""The C flags DAQP is rebuilt with (x86-64-v3: AVX, AVX2, BMI1/2, F16C, FMA, LZCNT, MOVBE)."""
CPU_FEATURES = ("avx", "avx2", "bmi1", "bmi2", "f16c", "fma", "abm", "movbe", "xsave")
"""The /proc/cpuinfo flags that x86-64-v3 code needs (``abm`` is LZCNT)."""
CPUINFO = Path("/proc/cpuinfo")
"""Where Linux lists the CPU's flags."""
MARKER = Path(sys.prefix) / "share" / "cnmpc-fleet" / "daqp-build.txt"
"""Written after a verified build: the daqp version and the flags it was built with."""
CHECK = (
    "import daqp, numpy as np; "
    "x = daqp.solve(np.eye(2), np.array([1.0, -1.0]), np.ones((1, 2)), "
    "np.array([1.0, 1.0, np.inf]), np.array([-1.0, -1.0, 0.5]), np.zeros(3, dtype=np.intc))[0]; "
    "assert np.allclose(x, [-0.5, 1.0]), x"
)
"""A QP whose answer is known, solved by the installed daqp in a fresh interpreter."""

Runner = Callable[[Sequence[str], dict[str, str]], "subprocess.CompletedProcess[str]"]


def _run(command: Sequence[str], env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run(list(command), env=env, capture_output=True, text=True, check=False)


def missing_features(cpuinfo: str) -> list[str]:
    """Return the :data:`CPU_FEATURES` that the first ``flags`` line of ``cpuinfo`` lacks."""
    flags: set[str] = set()
    for line in cpuinfo.splitlines():
        if line.startswith("flags"):
            flags.update(line.split(":", 1)[1].split())
            break
    return [feature for feature in CPU_FEATURES if feature not in flags]


def tuned_build_runs_here(
    marker: Path = MARKER, cpuinfo: Path = CPUINFO, machine: str | None = None
) -> bool:
    """Return False when the installed daqp is the x86-64-v3 build and this CPU cannot run it.

    That happens when an image built on a newer machine runs on an older node: calling the
    tuned daqp there would kill the controller with an illegal instruction, so
    :mod:`cnmpc_node.condensed` uses CasADi's DAQP plugin instead (the same answers, slower).
    """
    if installed_target(marker) == "x86-64":
        return True
    return cpu_unsupported(machine or platform.machine(), _read(cpuinfo)) is None


def cpu_unsupported(machine: str, cpuinfo: str) -> str | None:
    """Return why this CPU cannot run x86-64-v3 code, or None when it can."""
    if machine not in ("x86_64", "AMD64"):
        return f"the CPU is {machine}, not x86-64"
    missing = missing_features(cpuinfo)
    if missing:
        return f"the CPU lacks {', '.join(missing)}"
    return None


def unsupported(machine: str, cpuinfo: str, compiler: str | None) -> str | None:
    """Return why this machine cannot run (or build) x86-64-v3 code, or None when it can."""
    reason = cpu_unsupported(machine, cpuinfo)
    if reason is None and compiler is None:
        return "no C compiler (gcc or cc) on PATH"
    return reason


def unsupported_here() -> str | None:
    """Return :func:`unsupported` for this machine: its CPU, and gcc or cc on PATH."""
    return unsupported(
        platform.machine(), _read(CPUINFO), shutil.which("gcc") or shutil.which("cc")
    )


def _read(path: Path) -> str:
    return path.read_text() if path.exists() else ""


def installed_target(marker: Path = MARKER) -> str:
    """Return the CPU target the installed daqp was built for (the wheel's is x86-64)."""
    if not marker.exists():
        return "x86-64"
    return marker.read_text().split()[-1].removeprefix("-march=")


def build(version: str, run: Runner = _run, marker: Path = MARKER) -> tuple[bool, str]:
    """Rebuild daqp ``version`` with :data:`FLAGS` and check it; return (tuned, what happened).

    A failed build leaves the wheel installed (pip builds before it uninstalls); a build that
    fails the check is replaced by the wheel again.
    """
    wanted = f"{version} {FLAGS}\n"
    if marker.exists() and marker.read_text() == wanted:
        return True, f"daqp {version} already built with {FLAGS}"
    env = {**os.environ, "CFLAGS": FLAGS, "PIP_DISABLE_PIP_VERSION_CHECK": "1"}
    pip = [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--force-reinstall"]
    built = run([*pip, "--no-cache-dir", "--no-binary", "daqp", f"daqp=={version}"], env)
    if built.returncode != 0:
        tail = (built.stderr or built.stdout).strip().splitlines()[-1:]
        return False, f"keeping the daqp wheel: the source build failed ({' '.join(tail)})"
    checked = run([sys.executable, "-c", CHECK], env)
    if checked.returncode != 0:
        run([*pip, f"daqp=={version}"], env)
        return False, "keeping the daqp wheel: the source build failed its check"
    marker.parent.mkdir(parents=True, exist_ok=True)
    marker.write_text(wanted)
    return True, f"daqp {version} rebuilt from source with {FLAGS}"


def main(argv: Sequence[str] | None = None) -> int:
    """Rebuild daqp when this machine can run it; 0 when done or skipped, 2 with ``--require``
    when it could not be done."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--require", action="store_true", help="fail (exit 2) unless the tuned build is installed"
    )
    args = parser.parse_args(argv)
    try:
        version = importlib.metadata.version("daqp")
    except importlib.metadata.PackageNotFoundError:
        print("[daqp] daqp is not installed; nothing to rebuild")
        return 2 if args.require else 0
    reason = unsupported_here()
    if reason is not None:
        print(f"[daqp] keeping the daqp wheel: {reason}")
        return 2 if args.require else 0
    tuned, said = build(version)
    print(f"[daqp] {said}")
    return 0 if tuned or not args.require else 2


if __name__ == "__main__":
    sys.exit(main())

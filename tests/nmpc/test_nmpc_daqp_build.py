"""`make build-daqp` (cnmpc_node/daqp_build.py): when DAQP is rebuilt, and what a failure leaves."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

from cnmpc_node import condensed
from cnmpc_node.daqp_build import (
    CHECK,
    CPU_FEATURES,
    FLAGS,
    build,
    installed_target,
    tuned_build_runs_here,
    unsupported,
)

V3_CPU = "processor\t: 0\nflags\t\t: fpu sse2 " + " ".join(CPU_FEATURES) + " avx512f\n"


class Recorder:
    """Stands in for subprocess: records each command and answers with the given codes."""

    def __init__(self, codes: Sequence[int]) -> None:
        self.codes = list(codes)
        self.commands: list[list[str]] = []
        self.cflags: list[str | None] = []

    def __call__(
        self, command: Sequence[str], env: dict[str, str]
    ) -> subprocess.CompletedProcess[str]:
        self.commands.append(list(command))
        self.cflags.append(env.get("CFLAGS"))
        code = self.codes.pop(0) if self.codes else 0
        return subprocess.CompletedProcess(command, code, "", "error: no compiler" if code else "")


def test_only_an_x86_64_v3_cpu_with_a_compiler_gets_the_rebuild() -> None:
    assert unsupported("x86_64", V3_CPU, "/usr/bin/gcc") is None
    assert "aarch64" in (unsupported("aarch64", V3_CPU, "/usr/bin/gcc") or "")
    no_avx2 = V3_CPU.replace(" avx2 ", " ")
    assert "avx2" in (unsupported("x86_64", no_avx2, "/usr/bin/gcc") or "")
    assert "compiler" in (unsupported("x86_64", V3_CPU, None) or "")
    assert unsupported("x86_64", "", "/usr/bin/gcc") is not None


def test_a_verified_build_is_recorded_and_the_next_run_builds_nothing(tmp_path: Path) -> None:
    marker = tmp_path / "share" / "daqp-build.txt"
    run = Recorder([0, 0])
    tuned, said = build("0.11.0", run, marker)
    assert tuned and "rebuilt" in said
    install, check = run.commands
    assert install[-3:] == ["--no-binary", "daqp", "daqp==0.11.0"] and run.cflags[0] == FLAGS
    assert check[-1] == CHECK
    assert marker.read_text().split() == ["0.11.0", FLAGS]
    again = Recorder([])
    assert build("0.11.0", again, marker)[0] and again.commands == []
    newer = Recorder([0, 0])
    assert build("0.12.0", newer, marker)[0] and len(newer.commands) == 2


def test_a_failed_build_keeps_the_wheel_and_records_nothing(tmp_path: Path) -> None:
    marker = tmp_path / "daqp-build.txt"
    run = Recorder([1])
    tuned, said = build("0.11.0", run, marker)
    assert not tuned and "no compiler" in said
    assert len(run.commands) == 1 and not marker.exists()


def test_a_build_that_fails_its_check_is_replaced_by_the_wheel(tmp_path: Path) -> None:
    marker = tmp_path / "daqp-build.txt"
    run = Recorder([0, 1, 0])
    tuned, said = build("0.11.0", run, marker)
    assert not tuned and "check" in said and not marker.exists()
    reinstall = run.commands[-1]
    assert "--no-binary" not in reinstall and reinstall[-1] == "daqp==0.11.0"


def test_the_installed_daqp_solves_the_check_problem() -> None:
    done = subprocess.run([sys.executable, "-c", CHECK], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr


def test_a_tuned_daqp_is_not_used_on_a_cpu_that_cannot_run_it(tmp_path: Path) -> None:
    """An image built on a newer machine, on an older node: the controller must not die of an
    illegal instruction, so the tuned build counts as unusable there (the plugin solves)."""
    marker, cpuinfo = tmp_path / "daqp-build.txt", tmp_path / "cpuinfo"
    cpuinfo.write_text(V3_CPU.replace(" avx2 ", " "))
    assert tuned_build_runs_here(marker, cpuinfo, "x86_64")  # the wheel runs anywhere
    marker.write_text(f"0.7.2 {FLAGS}\n")
    assert not tuned_build_runs_here(marker, cpuinfo, "x86_64")
    cpuinfo.write_text(V3_CPU)
    assert tuned_build_runs_here(marker, cpuinfo, "x86_64")
    assert not tuned_build_runs_here(marker, cpuinfo, "aarch64")
    assert not tuned_build_runs_here(marker, tmp_path / "absent", "x86_64")


def test_the_controller_names_the_qp_solver_it_uses() -> None:
    backend = condensed.qp_backend()
    if getattr(condensed, "daqp") is None:  # noqa: B009 (not re-exported, so mypy has no type)
        assert backend.startswith("CasADi's DAQP plugin (")
    else:
        assert backend == f"daqp package ({installed_target()} build)"

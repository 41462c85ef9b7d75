"""`python -m cnmpc_fleet.ros.build_msgs`: the cache, the clear errors, and what setup installed.

No test builds the package (a first build is an explicit setup step, `make setup`); they check
that setup's build is the one the current interface files ask for, that a second run is a
no-op, and that a missing tool or wheel is one line naming what to install.
"""

from __future__ import annotations

import importlib
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from cnmpc_fleet.ros import build_msgs

VENV = Path(sys.prefix)


def test_setup_installed_the_package_built_from_the_current_files() -> None:
    assert build_msgs.is_installed(VENV, build_msgs.input_hash()), (
        "cnmpc_fleet_msgs in the venv was built from other interface files: run `make setup`"
    )
    msg = importlib.import_module("cnmpc_fleet_msgs.msg")
    assert msg.ControllerAssignment().generation == 0


def test_a_second_run_is_a_no_op() -> None:
    done = subprocess.run(
        [sys.executable, "-m", "cnmpc_fleet.ros.build_msgs", "--prefix", str(VENV)],
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    )
    assert "up to date" in done.stdout


def test_the_hash_follows_the_interface_files(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    copy = tmp_path / "interfaces" / build_msgs.PACKAGE
    shutil.copytree(build_msgs.PACKAGE_DIR, copy)
    monkeypatch.setattr(build_msgs, "HERE", tmp_path)
    monkeypatch.setattr(build_msgs, "PACKAGE_DIR", copy)
    repair = tmp_path / "cmake" / build_msgs.INCLUDE_REPAIR.name
    repair.parent.mkdir()
    shutil.copy(build_msgs.INCLUDE_REPAIR, repair)
    monkeypatch.setattr(build_msgs, "INCLUDE_REPAIR", repair)
    before = build_msgs.input_hash()
    assert build_msgs.input_hash() == before
    with (copy / "msg" / "LinkState.msg").open("a") as msg_file:
        msg_file.write("float64 extra\n")
    assert build_msgs.input_hash() != before


def test_a_missing_cmake_is_one_line_that_says_how_to_install_it(tmp_path: Path) -> None:
    done = subprocess.run(
        [sys.executable, "-m", "cnmpc_fleet.ros.build_msgs", "--prefix", str(VENV), "--force"],
        capture_output=True,
        text=True,
        timeout=120,
        env={"PATH": str(tmp_path)},
    )
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1
    assert "cmake" in lines[0] and "apt-get install cmake g++" in lines[0]


def test_a_prefix_without_the_generator_wheels_is_refused(tmp_path: Path) -> None:
    with pytest.raises(build_msgs.BuildError, match=r"ros-build") as error:
        build_msgs.build(tmp_path, force=True)
    assert error.value.status == 2

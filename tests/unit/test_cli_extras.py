"""The `fleet` CLI starts without the optional extras, as in the container image."""

from __future__ import annotations

import subprocess
import sys

WITHOUT_EXTRAS = """
import sys
sys.modules["mujoco"] = None  # what the image lacks: the [sim] and [plots] extras
sys.modules["matplotlib"] = None
from fleet_app.cli.main import main
sys.exit(main(sys.argv[1:]))
"""


def fleet_without_extras(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", WITHOUT_EXTRAS, *args],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )


def test_the_controller_commands_work_without_mujoco_and_matplotlib() -> None:
    for command in ("cnmpc", "proxy", "planner", "operator", "bench"):
        result = fleet_without_extras(command, "--help")
        assert result.returncode == 0, f"fleet {command}: {result.stderr[-500:]}"


def test_a_subcommand_of_a_missing_extra_says_what_to_install() -> None:
    for args in (("sim",), ("bench", "sim")):
        result = fleet_without_extras(*args)
        assert result.returncode == 2
        (line,) = result.stderr.strip().splitlines()
        assert "pip install 'cnmpc-fleet[sim]'" in line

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


ONE_SUBCOMMAND = """
import sys
from fleet_app.cli.main import SUBCOMMANDS, main
try:
    main(["cnmpc", "--help"])
except SystemExit:
    pass
print(",".join(name for name, path in SUBCOMMANDS if path in sys.modules))
"""


def test_a_subcommand_imports_only_its_own_module() -> None:
    """A pod runs one subcommand: `fleet cnmpc` must not pay for the other thirteen."""
    result = subprocess.run(
        [sys.executable, "-c", ONE_SUBCOMMAND],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert result.returncode == 0, result.stderr[-500:]
    assert result.stdout.strip().splitlines()[-1] == "cnmpc"
    full = fleet_without_extras("--help")
    assert full.returncode == 0
    assert "experiment" in full.stdout and "cnmpc" in full.stdout, "the help lists them all"

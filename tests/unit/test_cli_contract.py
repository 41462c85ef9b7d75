"""What every `fleet` subcommand promises a user: bad input is one line and exit 2, every flag
has help, `--agents` always counts agents, and no command takes a spec flag it ignores."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from fleet_app.cli.main import build_parser, main


def subparsers_of(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    """Every (sub)command parser below ``parser``, by its full name."""
    found: dict[str, argparse.ArgumentParser] = {}
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, child in action.choices.items():
                found[name] = child
                found.update({f"{name} {k}": v for k, v in subparsers_of(child).items()})
    return found


COMMANDS = subparsers_of(build_parser())


def one_line_exit_2(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    """Run ``fleet argv`` in-process; assert exit 2 and one stderr line; return that line."""
    with pytest.raises(SystemExit) as raised:
        main(argv)
    assert raised.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert "Traceback" not in err
    return err


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_every_flag_has_help(command: str) -> None:
    missing = [
        action.option_strings[0]
        for action in COMMANDS[command]._actions
        if action.option_strings and not action.help and action.help != argparse.SUPPRESS
    ]
    assert not missing, f"fleet {command}: flags without help: {missing}"


def test_agents_always_counts_agents() -> None:
    """`--agents` is a count (or counts) everywhere; controller agent ids are --agent-ids."""
    for command, parser in COMMANDS.items():
        for action in parser._actions:
            if "--agents" in action.option_strings:
                assert "agent ids" not in (action.help or ""), command
    ids = next(a for a in COMMANDS["cnmpc"]._actions if "--agent-ids" in a.option_strings)
    assert ids.required


@pytest.mark.parametrize(
    ("command", "absent"),
    [
        ("cnmpc", ("--agent-max", "--resources-cpu-min", "--failsafe-hold-after", "--image")),
        ("demo", ("--resources-cpu-min", "--image", "--replicas")),
        ("plan", ("--nmpc-horizon", "--failsafe-hold-after", "--image")),
    ],
)
def test_no_command_takes_a_spec_flag_it_ignores(command: str, absent: tuple[str, ...]) -> None:
    flags = {flag for action in COMMANDS[command]._actions for flag in action.option_strings}
    assert not flags & set(absent)


def test_the_demo_takes_the_failsafe_it_flies_with() -> None:
    from cnmpc_fleet.cli_support.spec_args import spec_from_args

    args = build_parser().parse_args(["demo", "--failsafe-hold-after", "0.7"])
    assert spec_from_args(args, fixed={"agents": 4}).failsafe.hold_after == 0.7


@pytest.mark.parametrize(
    "argv",
    [
        ["bench", "reconcile", "--agents", "a,b"],
        ["bench", "reconcile", "--repeats", "0"],
        ["bench", "solver", "--agents", "0"],
        ["bench", "solver", "--solvers", "nope"],
        ["bench", "solver", "--time-budget", "-1"],
        ["bench", "proxy", "--modes", "nope"],
        ["bench", "proxy", "--agents", "5000"],
        ["bench", "proxy", "--rate", "x"],
        ["bench", "sim", "--seconds", "-1"],
        ["bench", "sim", "--agents", "3,3"],
        ["calibrate", "--fraction", "2"],
        ["calibrate", "--agents", "1,x"],
        ["planner", "--fleet", "f", "--altitude", "0"],
        ["planner", "--fleet", "f", "--http", "nowhere"],
        ["operator", "--metrics", "1.2.3.4"],
        ["cnmpc", "--controller", "c", "--agent-ids", "0,1"],
        ["cnmpc", "--controller", "c", "--agent-ids", "2,2"],
        ["demo", "--schedule", "4,x"],
    ],
)
def test_bad_arguments_are_one_line_and_exit_2(
    argv: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    line = one_line_exit_2(argv, capsys)
    assert line.startswith("fleet ")


@pytest.mark.parametrize("command", [["operator"], ["planner", "--fleet", "demo"]])
def test_no_kubeconfig_is_one_line_and_exit_2(
    command: list[str],
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
    tmp_path: Path,
) -> None:
    monkeypatch.delenv("KUBERNETES_SERVICE_HOST", raising=False)
    monkeypatch.setenv("KUBECONFIG", str(tmp_path / "missing-kubeconfig"))
    monkeypatch.setenv("HOME", str(tmp_path))
    line = one_line_exit_2(command, capsys)
    assert "KUBECONFIG" in line and "fleet cluster env" in line


def test_crd_write_to_a_bad_path_is_one_line_and_exit_2(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    target = tmp_path / "no-such-dir" / "crd.yaml"
    line = one_line_exit_2(["crd", "--write", str(target)], capsys)
    assert line.startswith("fleet crd: error: --write") and str(target) in line
    blocker = tmp_path / "file"
    blocker.write_text("")
    line = one_line_exit_2(["crd", "--chart", str(blocker)], capsys)
    assert "--chart" in line


@pytest.mark.parametrize(
    ("manifest", "command"),
    [("deploy/operator/deployment.yaml", "operator"), ("deploy/planner/planner.yaml", "planner")],
)
def test_the_pods_args_are_what_the_cli_accepts(manifest: str, command: str) -> None:
    """The operator's and planner's pods serve /metrics on the port they declare."""
    import yaml

    root = Path(__file__).resolve().parents[2]
    (deployment,) = [
        d for d in yaml.safe_load_all((root / manifest).read_text()) if d["kind"] == "Deployment"
    ]
    (container,) = deployment["spec"]["template"]["spec"]["containers"]
    args = build_parser().parse_args(container["args"])
    assert args.command == command
    endpoint = args.metrics if command == "operator" else args.http
    ports = {p["name"]: p["containerPort"] for p in container["ports"]}
    assert endpoint == ("0.0.0.0", ports["http-metrics"])

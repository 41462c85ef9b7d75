"""Settings: flags over environment over defaults, and invalid values refused by name."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest
import yaml
from proxy_samples import KEY

from udp_proxy.cli import add_arguments, main
from udp_proxy.core import ProxyCore
from udp_proxy.metrics import ShellCounters, render
from udp_proxy.settings import ProxySettings, SettingsError
from udp_proxy.wire import DropReason

ROOT = Path(__file__).resolve().parents[2]


def parse(*argv: str, environ: dict[str, str] | None = None) -> ProxySettings:
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    return ProxySettings.from_args(parser.parse_args(argv), environ or {})


def test_defaults_are_loopback() -> None:
    settings = parse()
    assert settings.listen == ("127.0.0.1", 9000)
    assert settings.metrics == ("127.0.0.1", 9100)
    assert settings.fleet is None
    described = json.loads(settings.describe())
    assert described["listen"] == "127.0.0.1:9000" and described["metrics"] == "127.0.0.1:9100"


def test_flags_win_over_the_environment() -> None:
    environ = {
        "FLEET_PROXY_LISTEN": "127.0.0.1:7000",
        "FLEET_PROXY_METRICS": "off",
        "FLEET_NAME": "alpha",
    }
    settings = parse(environ=environ)
    assert (settings.listen, settings.metrics, settings.fleet) == (
        ("127.0.0.1", 7000),
        None,
        "alpha",
    )
    settings = parse("--listen", "localhost:0", "--fleet", "beta", environ=environ)
    assert (settings.listen, settings.fleet) == (("127.0.0.1", 0), "beta")


@pytest.mark.parametrize(
    ("argv", "environ", "named"),
    [
        (["--listen", "9000"], {}, "--listen"),
        (["--metrics", "127.0.0.1:70000"], {}, "--metrics"),
        ([], {"FLEET_PROXY_LISTEN": "nowhere"}, "FLEET_PROXY_LISTEN"),
        (["--link-rate", "0"], {}, "--link-rate"),
        (["--link-rate", "nan"], {}, "--link-rate"),
        (["--max-agent-id", "0"], {}, "--max-agent-id"),
        (["--loss-window", "5"], {}, "--loss-window"),
        (["--odometry-window", "0"], {}, "--odometry-window"),
        (["--receive-buffer", "10"], {}, "--receive-buffer"),
        (["--standby", "--workers", "2"], {}, "--standby"),
        (["--standby", "--listen", "127.0.0.1:0"], {}, "--standby"),
    ],
)
def test_invalid_settings_are_refused_naming_the_setting(
    argv: list[str], environ: dict[str, str], named: str
) -> None:
    with pytest.raises(SettingsError, match=f"^{named}: must be"):
        parse(*argv, environ=environ)


def test_the_cli_refuses_in_one_line_with_exit_code_2(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("FLEET_LINK_KEY", raising=False)
    monkeypatch.delenv("FLEET_LINK_KEY_FILE", raising=False)
    with pytest.raises(SystemExit) as exit_info:
        main(["--link-rate", "-1"])
    assert exit_info.value.code == 2
    assert (
        capsys.readouterr().err
        == "fleet proxy: error: --link-rate: must be (0, 100] Hz, got -1.0\n"
    )
    with pytest.raises(SystemExit):
        main([])
    assert "no link key" in capsys.readouterr().err


def test_metrics_list_every_drop_reason_from_the_start() -> None:
    text = render(ProxyCore(KEY).snapshot(), ShellCounters(), 0)
    for reason in DropReason:
        assert f'fleet_proxy_frames_dropped_total{{reason="{reason.value}"}} 0' in text
    assert 'fleet_proxy_commands_dropped_total{reason="not_owner"} 0' in text
    assert "fleet_proxy_assignment_generation NaN" in text
    assert "# TYPE fleet_proxy_datagrams_received_total counter" in text


def test_the_proxy_deployment_means_what_its_comments_say() -> None:
    """Parse the manifest's args and environment with the real parser: ports, key, state."""
    manifest = yaml.safe_load((ROOT / "deploy/proxy/deployment.yaml").read_text())
    pod = manifest["spec"]["template"]["spec"]
    (container,) = pod["containers"]
    assert container["args"][0] == "proxy"
    environ = {item["name"]: item["value"] for item in container["env"] if "value" in item}
    settings = parse(*container["args"][1:], environ=environ)
    ports = {port["name"]: port["containerPort"] for port in container["ports"]}
    assert settings.listen == ("0.0.0.0", ports["agents"])
    assert settings.metrics == ("0.0.0.0", ports["metrics"])
    assert settings.fleet == manifest["metadata"]["labels"]["app.kubernetes.io/instance"]
    mounts = {mount["name"]: mount["mountPath"] for mount in container["volumeMounts"]}
    assert settings.state_file is not None
    assert str(settings.state_file.parent) == mounts["state"]
    key = next(item for item in container["env"] if item["name"] == "FLEET_LINK_KEY")
    assert key["valueFrom"]["secretKeyRef"] == {"name": "demo-link-key", "key": "link.key"}
    volumes = {volume["name"]: volume for volume in pod["volumes"]}
    assert "emptyDir" in volumes["state"] and "link-key" not in volumes


def test_a_state_interval_out_of_range_is_refused() -> None:
    with pytest.raises(SettingsError, match=r"--state-interval: must be 0\.05\.\.60 s"):
        parse("--state-interval", "0")

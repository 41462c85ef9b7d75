"""Which environment confines Fast DDS to loopback, and when the user's choice is left alone."""

from __future__ import annotations

import pytest

from cnmpc_fleet.ros.dds_env import (
    LOOPBACK_PROFILE,
    PROFILES_ENV,
    RANGE_ENV,
    USER_CHOICES,
    confine_to_loopback,
    loopback_defaults,
)


def test_nothing_set_selects_the_shipped_loopback_profile() -> None:
    env: dict[str, str] = {"PATH": "/usr/bin"}
    assert confine_to_loopback(env) == {
        PROFILES_ENV: str(LOOPBACK_PROFILE),
        RANGE_ENV: "SYSTEM_DEFAULT",
    }
    assert env[PROFILES_ENV] == str(LOOPBACK_PROFILE)
    assert LOOPBACK_PROFILE.is_file()


@pytest.mark.parametrize("name", USER_CHOICES)
def test_any_discovery_choice_of_the_user_is_kept(name: str) -> None:
    env = {name: "127.0.0.1:11811" if "SERVER" in name else "x"}
    assert confine_to_loopback(env) == {}
    assert env == {name: env[name]}


def test_an_empty_variable_counts_as_unset() -> None:
    assert loopback_defaults({"ROS_DISCOVERY_SERVER": " "}) != {}

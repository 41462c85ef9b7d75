"""Settings every test process shares: DDS confined to loopback before any participant exists."""

from __future__ import annotations

import os
from pathlib import Path

from cnmpc_fleet.ros.dds_env import (
    DISCOVERY_SERVER_ENV,
    LOOPBACK_PROFILE,
    PROFILES_ENV,
    RANGE_ENV,
)

ROOT = Path(__file__).resolve().parents[1]
# Fast DDS (rclpy): the shipped loopback profile, whatever the developer's shell has set.
os.environ[PROFILES_ENV] = str(LOOPBACK_PROFILE)
os.environ[RANGE_ENV] = "SYSTEM_DEFAULT"
os.environ.pop(DISCOVERY_SERVER_ENV, None)
os.environ.setdefault("ROS_DOMAIN_ID", str(40 + os.getpid() % 50))
os.environ.setdefault("OMP_NUM_THREADS", "1")

from hypothesis import settings  # noqa: E402 - after the environment above

# CI runs a fixed sequence of examples (a failure there reproduces); developers' runs
# explore new ones each time.
settings.register_profile("ci", derandomize=True, deadline=None, print_blob=True)
settings.register_profile("dev", deadline=None, print_blob=True)
settings.load_profile("ci" if os.environ.get("CI") else "dev")

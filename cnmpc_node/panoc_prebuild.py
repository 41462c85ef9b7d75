"""Build the small PANOC problem the test suite solves (2 agents, N = 8), as a setup step.

`make build` runs this before pytest, so that no cargo build runs inside a test's timeout
and a fresh machine runs the PANOC test instead of skipping it. Without cargo or opengen, or
when the build fails (e.g. rustup with no default toolchain), it says so in one line and exits
0: PANOC is an optional baseline, and its test then skips in one line too.
"""

from __future__ import annotations

import fcntl
import sys

from cnmpc_fleet.spec.model import NmpcSpec
from cnmpc_node import panoc

TEST_AGENTS = 2
TEST_HORIZON = 8


def main() -> int:
    """Build under a lock in the cache, so that two setups at once build once."""
    panoc.CACHE.mkdir(parents=True, exist_ok=True)
    with open(panoc.CACHE / ".build.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        return _build()


def _build() -> int:
    spec = NmpcSpec(horizon=TEST_HORIZON)
    if panoc.is_built(spec, TEST_AGENTS):
        print(f"[panoc] cached: {panoc.library_path(spec, TEST_AGENTS)}")
        return 0
    missing = panoc.cargo_missing()
    if missing:
        print(f"[panoc] {missing}")
        return 0
    size = f"{TEST_AGENTS} agents, N = {TEST_HORIZON}"
    print(f"[panoc] building the test problem ({size}) with cargo, about 2 min cold")
    try:
        library = panoc.ensure_built(spec, TEST_AGENTS)
    except panoc.PanocUnavailableError as error:
        print(f"[panoc] {error}; the PANOC test will skip", file=sys.stderr)
        return 0
    print(f"[panoc] built {library}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

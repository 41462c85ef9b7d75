"""The operator's per-Fleet runner: never two passes of one Fleet at once, requests coalesce.

Only the concurrency logic: `Reconciler.run` (the pass itself, tested against the real
control plane in tests/cluster) is replaced by one that records what ran when, and that
blocks until the test lets it go, so no assertion depends on timing.
"""

from __future__ import annotations

import threading
from collections.abc import Callable

from fleet_operator.handlers import Reconciler

TIMEOUT_S = 10.0


class Recording(Reconciler):
    """A reconciler whose passes log ("start"/"end", fleet) and wait for ``gate``."""

    def __init__(self, gate: Callable[[str], None]) -> None:
        super().__init__(api=None)  # type: ignore[arg-type]
        self.gate = gate
        self.log: list[tuple[str, str]] = []
        self.lock = threading.Lock()
        self.done = threading.Semaphore(0)

    def run(self, namespace: str, name: str) -> None:
        with self.lock:
            self.log.append(("start", name))
        self.gate(name)
        with self.lock:
            self.log.append(("end", name))
        self.done.release()

    def passes(self, count: int) -> None:
        for _ in range(count):
            assert self.done.acquire(timeout=TIMEOUT_S), "a pass never finished"


def never_overlapping(log: list[tuple[str, str]]) -> bool:
    return all(log[i][0] == "start" and log[i + 1][0] == "end" for i in range(0, len(log), 2))


def test_requests_during_a_pass_coalesce_into_one_more_pass() -> None:
    release = threading.Event()
    reconciler = Recording(lambda _name: release.wait(TIMEOUT_S))
    for _ in range(10):
        reconciler.request("ns", "fleet")
    release.set()
    reconciler.passes(2)
    assert not reconciler.done.acquire(timeout=0.5), "exactly one more pass, not ten"
    assert never_overlapping(reconciler.log)


def test_run_exclusive_waits_for_the_background_pass() -> None:
    release = threading.Event()
    entered = threading.Event()

    def gate(_name: str) -> None:
        entered.set()
        release.wait(TIMEOUT_S)

    reconciler = Recording(gate)
    reconciler.request("ns", "fleet")
    assert entered.wait(TIMEOUT_S)
    exclusive = threading.Thread(target=reconciler.run_exclusive, args=("ns", "fleet"))
    exclusive.start()
    exclusive.join(timeout=0.3)
    assert exclusive.is_alive() and reconciler.log == [("start", "fleet")], "it waits"
    release.set()
    exclusive.join(timeout=TIMEOUT_S)
    assert not exclusive.is_alive()
    assert reconciler.log == [("start", "fleet"), ("end", "fleet")] * 2


def test_different_fleets_run_at_the_same_time() -> None:
    together = threading.Barrier(3, timeout=TIMEOUT_S)
    reconciler = Recording(lambda _name: together.wait())
    threads = [
        threading.Thread(target=reconciler.run_exclusive, args=("ns", f"fleet-{i}"))
        for i in range(3)
    ]
    for thread in threads:
        thread.start()
    reconciler.passes(3)
    assert not together.broken, "all three passes were inside run() at once"

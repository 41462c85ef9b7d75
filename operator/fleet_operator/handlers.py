"""kopf handlers: thin triggers around one level-triggered reconcile per Fleet.

Fleet create/update/resume reconcile at once (errors go back to kopf for retry); a 1 Hz
ticker (the paper's scheduler rate) and events of owned Deployments/Services request a
reconcile that a per-Fleet coalescing runner performs, so a burst of events costs one pass.
No handler needs a finalizer: owner references let the garbage collector delete the
controllers of a deleted Fleet even while the operator is down.
"""

from __future__ import annotations

import datetime
import logging
import threading
import time
from collections.abc import Mapping, Sequence
from typing import Any

import kopf
from kubernetes.client.exceptions import ApiException

from fleet_operator.adaptive_loop import AdaptiveLoop
from fleet_operator.desired import FLEET_LABEL, MANAGED_BY, FleetRef
from fleet_operator.events import assignment_events
from fleet_operator.kube import GROUP, PLURAL, VERSION, FleetApi, apply_all
from fleet_operator.metrics import OperatorMetrics
from fleet_operator.reconcile import ClusterView, reconcile

LOG = logging.getLogger("fleet_operator")
SCHEDULER_PERIOD = 1.0
"""Seconds between status refreshes (the paper's scheduler runs at 1 Hz)."""


def now_text() -> str:
    """Return the current UTC time as an RFC 3339 timestamp."""
    return datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def changed_status(current: Mapping[str, Any], new: Mapping[str, Any]) -> dict[str, Any]:
    """Return the top-level status keys whose value differs (an empty dict means no patch)."""
    return {key: value for key, value in new.items() if current.get(key) != value}


def _newly_true(
    before: Mapping[str, Any], after: Mapping[str, Any], kind: str
) -> dict[str, Any] | None:
    """Return condition ``kind`` of ``after`` if it turned True since ``before``."""

    def find(status: Mapping[str, Any]) -> dict[str, Any]:
        return next((c for c in status.get("conditions") or [] if c.get("type") == kind), {})

    now, then = find(after), find(before)
    turned = now.get("status") == "True" and (
        then.get("status") != "True" or then.get("reason") != now.get("reason")
    )
    return now if turned else None


class Reconciler:
    """Runs reconciles, at most one at a time per Fleet, coalescing requests that pile up."""

    def __init__(self, api: FleetApi) -> None:
        self.api = api
        self.metrics = OperatorMetrics()
        self._guard = threading.Lock()
        self._idle = threading.Condition(self._guard)
        """notified whenever a Fleet's pass ends (its key leaves ``_running``)"""
        self._running: set[tuple[str, str]] = set()
        self._pending: set[tuple[str, str]] = set()

    def run(self, namespace: str, name: str, adaptive: dict[str, Any] | None = None) -> None:
        """Reconcile one Fleet now, in the calling thread (timed and counted).

        ``adaptive`` is a new ``status.adaptive`` block from the adaptive loop to write.
        """
        started = time.monotonic()
        try:
            applied, deleted = self._run(namespace, name, adaptive)
        except Exception:
            self.metrics.record(time.monotonic() - started, failed=True)
            raise
        self.metrics.record(
            time.monotonic() - started, failed=False, applied=applied, deleted=deleted
        )

    def _run(
        self, namespace: str, name: str, adaptive: dict[str, Any] | None = None
    ) -> tuple[int, int]:
        """One pass; returns how many objects it applied and deleted."""
        body = self.api.get_fleet(namespace, name)
        if body is None:
            return 0, 0
        fleet = FleetRef(name, namespace)
        unschedulable, restarts = self.api.pod_states(namespace, name)
        view = ClusterView(
            live=self.api.owned(namespace, name),
            nodes=self.api.nodes(),
            unschedulable=unschedulable,
            restarts=restarts,
        )
        current = body.get("status") or {}
        status = current if adaptive is None else {**current, "adaptive": adaptive}
        outcome = reconcile(
            fleet,
            body.get("spec") or {},
            int(body["metadata"].get("generation", 0)),
            status,
            view,
            now_text(),
            adopt=lambda objects: kopf.adopt(objects, owner=body),
        )
        apply_all(self.api, namespace, outcome.changes.apply, outcome.changes.delete)
        if changed_status(current, outcome.status):
            self.api.replace_fleet_status(namespace, name, {**current, **outcome.status})
        newly_degraded = _newly_true(status, outcome.status, "Degraded")
        if newly_degraded is not None:
            self.api.post_event(body, newly_degraded["reason"], newly_degraded["message"])
            self.metrics.event()
        for event in assignment_events(status, outcome.status):
            self.api.post_event(body, event.reason, event.message, event.kind)
            self.metrics.event()
        if outcome.changes.apply or outcome.changes.delete:
            LOG.info(
                "fleet %s/%s: applied %d, deleted %d",
                namespace,
                name,
                len(outcome.changes.apply),
                len(outcome.changes.delete),
            )
        return len(outcome.changes.apply), len(outcome.changes.delete)

    def request(self, namespace: str, name: str) -> None:
        """Reconcile soon: now if idle, else once more after the running pass."""
        key = (namespace, name)
        with self._guard:
            if key in self._running:
                self._pending.add(key)
                return
            self._running.add(key)
        threading.Thread(target=self._drain, args=(key,), daemon=True).start()

    def _drain(self, key: tuple[str, str]) -> None:
        while True:
            try:
                self.run(*key)
            except Exception:
                LOG.exception("reconcile of %s/%s failed; the timer retries", *key)
            with self._guard:
                if key not in self._pending:
                    self._running.discard(key)
                    self._idle.notify_all()
                    return
                self._pending.discard(key)

    def run_exclusive(
        self, namespace: str, name: str, adaptive: dict[str, Any] | None = None
    ) -> None:
        """Reconcile now, waiting for a background pass of the same Fleet to finish first."""
        key = (namespace, name)
        with self._idle:
            self._idle.wait_for(lambda: key not in self._running)
            self._running.add(key)
        try:
            if adaptive is None:
                self.run(namespace, name)
            else:
                self.run(namespace, name, adaptive=adaptive)
        finally:
            with self._idle:
                self._running.discard(key)
                pending = key in self._pending
                self._pending.discard(key)
                self._idle.notify_all()
            if pending:
                self.request(namespace, name)


RECONCILER: Reconciler | None = None


def reconciler() -> Reconciler:
    """Return the process-wide reconciler (created at operator start-up)."""
    global RECONCILER
    if RECONCILER is None:
        RECONCILER = Reconciler(FleetApi())
    return RECONCILER


@kopf.on.startup()
def configure(settings: kopf.OperatorSettings, **_: Any) -> None:
    """Quiet per-tick events, no peering objects, and a clear field manager."""
    settings.posting.level = logging.WARNING
    settings.peering.standalone = True
    # No runtime scanning of CRDs and namespaces: resources are resolved once at start-up
    # through discovery, so the operator needs no cluster-wide CRD/namespace read access.
    # The Fleet CRD must therefore exist before the operator starts (the chart ensures it).
    settings.scanning.disabled = True
    settings.watching.server_timeout = 300
    reconciler()
    global TICKER, ADAPTIVE_LOOP
    TICKER = SchedulerTicker(WATCHED_NAMESPACES)
    TICKER.start()
    if ADAPTIVE:
        ADAPTIVE_LOOP = AdaptiveLoop(
            reconciler().api, reconciler().run_exclusive, WATCHED_NAMESPACES
        )
        ADAPTIVE_LOOP.start()


@kopf.on.resume(GROUP, VERSION, PLURAL)
@kopf.on.create(GROUP, VERSION, PLURAL)
@kopf.on.update(GROUP, VERSION, PLURAL, field="spec")
def on_fleet_change(namespace: str, name: str, reason: str, **_: Any) -> None:
    """Reconcile as soon as a Fleet appears, changes or the operator restarts."""
    try:
        reconciler().run_exclusive(namespace, name)
        LOG.info("fleet %s/%s: %s handled", namespace, name, reason)
    except ApiException as error:
        if error.status in {409, 429} or error.status >= 500:
            raise kopf.TemporaryError(
                f"apiserver said {error.status}: {error.reason}", delay=1
            ) from error
        raise


class SchedulerTicker:
    """Requests a reconcile of every Fleet once per period (the paper's 1 Hz scheduler).

    A plain thread rather than ``kopf.timer``: kopf timers put a finalizer on every Fleet,
    which would block ``kubectl delete fleet`` whenever the operator is not running.
    """

    def __init__(self, namespaces: Sequence[str], period: float = SCHEDULER_PERIOD) -> None:
        self.namespaces = list(namespaces)
        self.period = period
        self.stopped = threading.Event()

    def start(self) -> None:
        """Run the ticker in a daemon thread."""
        threading.Thread(target=self._loop, name="scheduler-ticker", daemon=True).start()

    def _loop(self) -> None:
        while not self.stopped.wait(self.period):
            try:
                for namespace, name in reconciler().api.list_fleets(self.namespaces):
                    reconciler().request(namespace, name)
            except Exception:
                LOG.exception("scheduler tick failed")


WATCHED_NAMESPACES: list[str] = []
"""Namespaces the operator serves (empty: all); set by `fleet operator` before kopf starts."""

TICKER: SchedulerTicker | None = None
ADAPTIVE = False
"""Run the adaptive loop (solve times over ROS 2); set by `fleet operator --adaptive`."""
ADAPTIVE_LOOP: AdaptiveLoop | None = None


@kopf.on.cleanup()
def stop_ticker(**_: Any) -> None:
    """Stop the scheduler ticker when the operator shuts down."""
    if TICKER is not None:
        TICKER.stopped.set()
    if ADAPTIVE_LOOP is not None:
        ADAPTIVE_LOOP.stop()


@kopf.on.event("apps", "v1", "deployments", labels={"app.kubernetes.io/managed-by": MANAGED_BY})
@kopf.on.event("", "v1", "services", labels={"app.kubernetes.io/managed-by": MANAGED_BY})
def on_owned_object(namespace: str, labels: Mapping[str, str], **_: Any) -> None:
    """React to a change or deletion of an owned object without waiting for the timer."""
    fleet = labels.get(FLEET_LABEL)
    if fleet:
        reconciler().request(namespace, fleet)

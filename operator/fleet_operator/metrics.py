"""The operator's Prometheus metrics (`fleet operator --metrics HOST:PORT`)."""

from __future__ import annotations

import threading

from cnmpc_fleet.http.probes import histogram_lines, metric_lines

BUCKETS = (0.01, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0)
"""Upper bounds [s] of the reconcile-duration histogram."""


class OperatorMetrics:
    """Counters of the reconciles, safe to update from the reconciler's threads."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.reconciles = 0
        self.failures = 0
        self.applied = 0
        self.deleted = 0
        self.events = 0
        self._buckets = [0] * len(BUCKETS)
        self._seconds = 0.0

    def record(self, seconds: float, *, failed: bool, applied: int = 0, deleted: int = 0) -> None:
        """Count one reconcile pass that took ``seconds``."""
        with self._lock:
            self.reconciles += 1
            self.failures += int(failed)
            self.applied += applied
            self.deleted += deleted
            self._seconds += seconds
            for index, bound in enumerate(BUCKETS):
                if seconds <= bound:
                    self._buckets[index] += 1

    def event(self) -> None:
        """Count one Event posted on a Fleet."""
        with self._lock:
            self.events += 1

    def render(self) -> str:
        """Render every metric as Prometheus text."""
        with self._lock:
            lines = [
                *histogram_lines(
                    "fleet_operator_reconcile_seconds",
                    "Duration of one reconcile pass of a Fleet",
                    "",
                    list(zip(BUCKETS, self._buckets, strict=True)),
                    self._seconds,
                    self.reconciles,
                ),
                *metric_lines(
                    "fleet_operator_reconcile_failures_total",
                    "Reconcile passes that raised (retried by the 1 Hz ticker)",
                    "counter",
                    self.failures,
                ),
                *metric_lines(
                    "fleet_operator_objects_applied_total",
                    "Deployments and Services server-side applied",
                    "counter",
                    self.applied,
                ),
                *metric_lines(
                    "fleet_operator_objects_deleted_total",
                    "Deployments and Services deleted",
                    "counter",
                    self.deleted,
                ),
                *metric_lines(
                    "fleet_operator_events_total", "Events posted on Fleets", "counter", self.events
                ),
            ]
        return "\n".join(lines) + "\n"

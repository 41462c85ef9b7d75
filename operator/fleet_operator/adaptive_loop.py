"""The adaptive loop: solve times in from ROS 2, decisions out to the Fleet and its pods.

A thin shell around `adaptive.AdaptivePolicy`: it subscribes to ``/fleet/controller_status``
(every CNMPC publishes its solve-time p95 there once a second), and once a second, for every
Fleet with ``spec.adaptive.enabled``, it builds the controllers' views from the status, the
pods and the nodes, asks the policy, hands the new ``status.adaptive`` to the reconciler (the
one writer of the status, which also states the ``Adapted`` condition and re-partitions when
agentMax moved), posts each decision as an Event and resizes pods in place. If the apiserver
refuses the ``resize`` subresource, the Fleet switches to mode ``rollout``: the boost goes
into the Deployment's template and the pods roll (surge first, as always).

Controller names are per Fleet (``cnmpc-<k>``) but the status topic carries no Fleet name, so
one ROS domain serves one Fleet, as one proxy does.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any

from kubernetes.client.exceptions import ApiException

from cnmpc_fleet.spec.parse import SpecError, parse_spec
from fleet_operator.adaptive import RESIZE, ROLLOUT, AdaptivePolicy, AdaptiveState, Sample
from fleet_operator.adaptive_views import controller_views, node_room, resize_patches
from fleet_operator.desired import FLEET_LABEL
from fleet_operator.kube import FleetApi

LOG = logging.getLogger("fleet_operator.adaptive")
STATUS_TOPIC = "/fleet/controller_status"
RESIZE_REFUSED = {400, 403, 404, 405, 422}
"""apiserver answers meaning "no in-place resize here" (old cluster, feature off, refused)."""

RunWithStatus = Callable[[str, str, dict[str, Any]], None]
"""Reconcile one Fleet now with this ``status.adaptive`` block (namespace, name, block)."""


class AdaptiveLoop:
    """Feeds controller statuses to one policy per Fleet and applies what it decides."""

    def __init__(
        self,
        api: FleetApi,
        reconcile_with: RunWithStatus,
        namespaces: Sequence[str],
        period: float = 1.0,
    ) -> None:
        self.api, self.reconcile_with, self.namespaces = api, reconcile_with, list(namespaces)
        self.period = period
        self.stopped = threading.Event()
        self._samples: deque[Sample] = deque(maxlen=10000)
        self._policies: dict[tuple[str, str], AdaptivePolicy] = {}
        self._transport: Any = None

    def on_status(self, msg: Any) -> None:
        """Queue one ``ControllerStatus`` (called on the transport's thread)."""
        self._samples.append(
            Sample(str(msg.controller_id), int(msg.generation), float(msg.solve_time_p95), 0.0)
        )

    def start(self) -> None:
        """Subscribe to the status topic and run the loop in a daemon thread."""
        from cnmpc_fleet.ros.fleet_msgs import ControllerStatus
        from cnmpc_fleet.ros.transport import open_transport

        self._transport = open_transport("fleet_operator_adaptive")
        self._transport.subscribe(STATUS_TOPIC, ControllerStatus, self.on_status)
        threading.Thread(target=self._loop, name="adaptive-loop", daemon=True).start()

    def stop(self) -> None:
        """Stop the loop and close the transport."""
        self.stopped.set()
        if self._transport is not None:
            self._transport.close()

    def _loop(self) -> None:
        while not self.stopped.wait(self.period):
            try:
                self.tick(time.monotonic())
            except Exception:
                LOG.exception("adaptive tick failed")

    def tick(self, now: float) -> None:
        """Take the queued samples and decide once for every adaptive Fleet."""
        samples = [replace(s, time=now) for s in self._drain()]
        fleets = self.api.list_fleets(self.namespaces)
        if not fleets:
            return
        pods = self.api.all_pods()
        room = node_room(pods, self.api.nodes())
        for namespace, name in fleets:
            body = self.api.get_fleet(namespace, name)
            if body is not None:
                self._tick_fleet(body, samples, pods, room, now)

    def _tick_fleet(
        self,
        body: dict[str, Any],
        samples: list[Sample],
        pods: list[dict[str, Any]],
        room: dict[str, int],
        now: float,
    ) -> None:
        namespace, name = body["metadata"]["namespace"], body["metadata"]["name"]
        try:
            spec = parse_spec(body.get("spec") or {})
        except SpecError:
            return
        status = body.get("status") or {}
        if not spec.adaptive.enabled and "adaptive" not in status:
            return
        policy = self._policies.setdefault((namespace, name), AdaptivePolicy())
        config, ts = spec.adaptive, spec.nmpc.sampling_time
        for sample in samples:
            policy.observe(sample, config.threshold * ts, config.release * ts)
        fleet_pods = [
            p
            for p in pods
            if p["metadata"].get("namespace") == namespace
            and (p["metadata"].get("labels") or {}).get(FLEET_LABEL) == name
        ]
        state = AdaptiveState.from_status(status)
        views = controller_views(status, fleet_pods, room, state)
        new_state, decisions = policy.decide(spec, state, views, now)
        if new_state.as_status() != status.get("adaptive"):
            self.reconcile_with(namespace, name, new_state.as_status())
        for decision in decisions:
            LOG.info("fleet %s/%s: %s %s", namespace, name, decision.kind, decision.message)
            self.api.post_event(body, decision.kind, decision.message, kind="Normal")
        if new_state.mode == RESIZE:
            self._resize(namespace, name, status, fleet_pods, new_state)

    def _resize(
        self,
        namespace: str,
        name: str,
        status: dict[str, Any],
        fleet_pods: list[dict[str, Any]],
        state: AdaptiveState,
    ) -> None:
        for pod, patch in resize_patches(status, fleet_pods, state):
            try:
                self.api.resize_pod(namespace, pod, patch)
                LOG.info("pod %s/%s resized in place: %s", namespace, pod, patch)
            except ApiException as error:
                if error.status not in RESIZE_REFUSED:
                    raise
                LOG.warning(
                    "fleet %s/%s: in-place resize refused (%s %s); rolling out instead",
                    namespace,
                    name,
                    error.status,
                    error.reason,
                )
                self.reconcile_with(namespace, name, replace(state, mode=ROLLOUT).as_status())
                return

    def _drain(self) -> list[Sample]:
        drained = []
        while self._samples:
            drained.append(self._samples.popleft())
        return drained

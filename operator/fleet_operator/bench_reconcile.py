"""`fleet bench reconcile`: time from a Fleet change to all its CNMPC pods Running (kwok).

Runs on the local control plane. For each fleet size it creates the Fleet, waits until
every controller's pod is Running, then scales to zero and waits for the pods to go. The
baseline, in the same run, applies the very same Deployments and Services directly (no
operator), which is the floor set by the apiserver, scheduler and kwok.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import Any

from cnmpc_fleet.bench.report import print_table, summary, write_json
from cnmpc_fleet.cli_support.argtypes import bounded_int, int_list
from cnmpc_fleet.contracts import API_GROUP, API_VERSION, KIND
from cnmpc_fleet.spec.parse import parse_spec
from fleet_operator.desired import FLEET_LABEL, FleetRef, desired_objects
from fleet_operator.plan import make_plan

Progress = Callable[[str], None]
FLEET_NAME = "bench"
BENCH_RESOURCES = {
    "cpuPerAgent": 0.01,
    "cpuMin": 0.05,
    "cpuMax": 0.2,
    "memPerAgent": 1,
    "memMin": 32,
    "memMax": 64,
}
"""Small CNMPC requests, so 143 controllers fit on Table I's nodes (52 cores): the benchmark
measures reconcile latency, not capacity (with the default model 1000 agents need ~120 cores
and most pods stay Pending, which the operator reports as Degraded)."""


def add_bench(subparsers: Any) -> None:
    """Register ``reconcile`` under ``fleet bench``."""
    parser = subparsers.add_parser("reconcile", help="Fleet change to CNMPC pods Running")
    parser.add_argument(
        "--agents",
        type=int_list(1, 100_000),
        default=[21, 100, 1000],
        metavar="N[,N...]",
        help="fleet sizes to measure, comma-separated (default 21,100,1000)",
    )
    parser.add_argument(
        "--agent-max",
        type=bounded_int(1, 1000),
        default=7,
        help="agentMax of the benchmark Fleet (default 7)",
    )
    parser.add_argument(
        "--repeats", type=bounded_int(1, 100), default=5, help="runs per size (default 5)"
    )
    parser.add_argument(
        "--out", type=Path, default=Path("results"), metavar="DIR", help="where the JSON goes"
    )
    parser.set_defaults(func=_main)


def _main(args: argparse.Namespace) -> int:
    result = run(
        args.agents, args.agent_max, args.repeats, args.out, lambda line: print(line, flush=True)
    )
    rows = [
        [
            row["agents"],
            row["controllers"],
            row["operator"]["median"],
            row["operator"]["p95"],
            row["baseline"]["median"],
            row["baseline"]["p95"],
        ]
        for row in result["sizes"]
    ]
    print_table(
        "fleet bench reconcile: seconds from change to all pods Running",
        [
            "agents",
            "controllers",
            "operator median",
            "operator p95",
            "direct apply median",
            "direct apply p95",
        ],
        rows,
    )
    print(f"result: {result['path']}")
    return 0


class Bench:
    """The cluster, a namespace and an operator process for one benchmark run."""

    def __init__(self, progress: Progress) -> None:
        from kubernetes import client, config

        from local_cluster import local
        from local_cluster.handle import KubeCluster
        from local_cluster.kubectl import Kubectl

        self.progress = progress
        self.info = local.up(progress=progress)
        config.load_kube_config(str(self.info.kubeconfig))
        self.core = client.CoreV1Api()
        self.custom = client.CustomObjectsApi()
        self.namespace = f"bench-{uuid.uuid4().hex[:6]}"
        self._kubectl = Kubectl(self.info, timeout=300)
        self._kubectl("apply", "-f", str(Path(__file__).resolve().parents[2] / "deploy/crds"))
        KubeCluster(self.info).wait_established()
        self._kubectl("create", "namespace", self.namespace)
        self.operator: subprocess.Popen[bytes] | None = None

    def start_operator(self, log: Path) -> None:
        env = {**os.environ, "KUBECONFIG": str(self.info.kubeconfig)}
        with log.open("wb") as sink:
            self.operator = subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "fleet_app.cli.main",
                    "operator",
                    "--namespace",
                    self.namespace,
                ],
                stdout=sink,
                stderr=subprocess.STDOUT,
                env=env,
                start_new_session=True,
            )
        _wait(lambda: "Initial authentication has finished" in log.read_text(), 60)

    def close(self) -> None:
        if self.operator and self.operator.poll() is None:
            os.killpg(self.operator.pid, signal.SIGTERM)
            self.operator.wait(timeout=30)
        self._kubectl("delete", "namespace", self.namespace, "--wait=false")

    def running_pods(self) -> int:
        pods = self.core.list_namespaced_pod(
            self.namespace, label_selector=FLEET_LABEL, _preload_content=False
        )
        items = json.loads(pods.data)["items"]
        return sum(
            1
            for p in items
            if p.get("status", {}).get("phase") == "Running"
            and not p["metadata"].get("deletionTimestamp")
        )

    def all_pods(self) -> int:
        pods = self.core.list_namespaced_pod(self.namespace, _preload_content=False)
        return len(json.loads(pods.data)["items"])

    def set_agents(self, agents: int, agent_max: int) -> None:
        body = {
            "apiVersion": f"{API_GROUP}/{API_VERSION}",
            "kind": KIND,
            "metadata": {"name": FLEET_NAME, "namespace": self.namespace},
            "spec": {"agents": agents, "agentMax": agent_max, "resources": BENCH_RESOURCES},
        }
        self._kubectl("apply", "-f", "-", input=json.dumps(body))

    def time_operator(self, agents: int, agent_max: int) -> float:
        controllers = -(-agents // agent_max)
        start = time.monotonic()
        self.set_agents(agents, agent_max)
        _wait(lambda: self.running_pods() == controllers, 300)
        elapsed = time.monotonic() - start
        self.set_agents(0, agent_max)
        _wait(lambda: self.all_pods() == 0, 300)
        return elapsed

    def time_direct(self, agents: int, agent_max: int) -> float:
        """Apply the operator's objects ourselves, without ownerReferences, and time it."""
        spec = parse_spec({"agents": agents, "agentMax": agent_max, "resources": BENCH_RESOURCES})
        plan = make_plan(spec)
        objects = desired_objects(
            FleetRef("direct", self.namespace), spec, plan, {c.name: 1 for c in plan.controllers}
        )
        document = json.dumps({"apiVersion": "v1", "kind": "List", "items": objects})
        start = time.monotonic()
        self._kubectl("apply", "--server-side", "-f", "-", input=document)
        _wait(lambda: self.running_pods() == len(plan.controllers), 300)
        elapsed = time.monotonic() - start
        self._kubectl(
            "-n", self.namespace, "delete", "deployments,services", "-l", f"{FLEET_LABEL}=direct"
        )
        _wait(lambda: self.all_pods() == 0, 300)
        return elapsed


def _wait(probe: Callable[[], bool], timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while not probe():
        if time.monotonic() > deadline:
            raise TimeoutError(f"benchmark step did not finish within {timeout}s")
        time.sleep(0.05)


def run(
    sizes: list[int], agent_max: int, repeats: int, out_dir: Path, progress: Progress
) -> dict[str, Any]:
    """Measure every size ``repeats`` times with the operator and with a direct apply."""
    bench = Bench(progress)
    rows: list[dict[str, Any]] = []
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        bench.start_operator(out_dir / "bench-reconcile-operator.log")
        for agents in sizes:
            operator_times, direct_times = [], []
            for repeat in range(repeats):
                operator_times.append(bench.time_operator(agents, agent_max))
                direct_times.append(bench.time_direct(agents, agent_max))
                progress(
                    f"[bench reconcile] {agents} agents, run {repeat + 1}/{repeats}: "
                    f"operator {operator_times[-1]:.2f}s, direct {direct_times[-1]:.2f}s"
                )
            rows.append(
                {
                    "agents": agents,
                    "controllers": -(-agents // agent_max),
                    "operator": summary(operator_times),
                    "baseline": summary(direct_times),
                    "operator_samples": operator_times,
                    "baseline_samples": direct_times,
                }
            )
    finally:
        bench.close()
    result: dict[str, Any] = {
        "benchmark": "reconcile",
        "agent_max": agent_max,
        "repeats": repeats,
        "sizes": rows,
    }
    result["path"] = str(write_json(result, out_dir, "bench-reconcile"))
    return result

"""Fig. 5 as a bench: CPU use and deadline misses with scheduling (3x7) and without (1x21).

Each controller is a paced closed loop (one solve per samplingTime, `cnmpc_node.closed_loop`)
in a child process inside its own cgroup whose CFS quota is the limit Eq. 1 gives its agent
count and whose weight is its request, under a parent weighted by this machine's cores, as
the kubelet sets up a node's pods; CPU use is read from each cgroup's usage
counter twice a second, from the moment each controller's loop starts (imports and solver
builds are not control steps). The two layouts fly the same 21 agents one after the other in the
same run, so they meet the same machine. Root needed (cgroups).

``python -m fleet_app.experiment.scheduling_bench`` runs it alone; `fleet experiment`
runs it as part of the paper's experiment and records it for Fig. 5.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from cnmpc_fleet.spec.model import ResourceModel
from cnmpc_node.calibrate_limits import LOOP, NodeGroup, QuotaGroup
from fleet_app.experiment.record import BenchConfiguration
from fleet_operator.resources import controller_resources

SAMPLE_PERIOD = 0.5


@dataclass(frozen=True)
class Layout:
    """How the 21 agents are split."""

    name: str
    label: str
    counts: tuple[int, ...]


LAYOUTS = (
    Layout("scheduled", "with scheduling: 3 x 7 (agentMax 7)", (7, 7, 7)),
    Layout("unscheduled", "without: 1 x 21", (21,)),
)


def run_layout(
    layout: Layout,
    resources: ResourceModel,
    steps: int,
    horizon: int,
    progress: Callable[[str], None],
) -> BenchConfiguration:
    """Run every controller of ``layout`` at once, each in its cgroup; return what it used."""
    node = NodeGroup(float(os.cpu_count() or 1))
    groups = []
    for count in layout.counts:
        planned = controller_resources(count, resources)
        groups.append(
            QuotaGroup(
                planned.limits.millicores / 1000,
                request_cores=planned.requests.millicores / 1000,
                parent=node,
                prefix="fleet-pod-",
            )
        )
    children: list[subprocess.Popen[str]] = []
    result = BenchConfiguration(layout.label, len(layout.counts), layout.counts[0])
    try:
        for group, count in zip(groups, layout.counts, strict=True):
            argv = [sys.executable, "-m", "cnmpc_node.calibrate_limits"]
            argv += [str(count), str(steps), str(horizon)]
            children.append(
                subprocess.Popen(argv, stdout=subprocess.PIPE, text=True, preexec_fn=group.join)
            )
        baseline = []
        for child, group in zip(children, groups, strict=True):
            assert child.stdout is not None
            if child.stdout.readline().strip() != LOOP:
                raise RuntimeError(f"a {layout.name} controller did not start its loop")
            baseline.append(group.usage_seconds())
        start = time.monotonic()
        last = [g.usage_seconds() for g in groups]
        while any(child.poll() is None for child in children):
            time.sleep(SAMPLE_PERIOD)
            usage = [g.usage_seconds() for g in groups]
            cores = sum(u - v for u, v in zip(usage, last, strict=True)) / SAMPLE_PERIOD
            result.cpu_cores.add(time.monotonic() - start, cores)
            last = usage
        outputs = [child.communicate()[0] for child in children]
        for child, output in zip(children, outputs, strict=True):
            if child.returncode:
                raise RuntimeError(f"a {layout.name} controller failed (exit {child.returncode})")
            data = json.loads(output.strip().splitlines()[-1])
            result.deadline_misses += int(data["deadline_misses"])
        result.cpu_seconds = sum(g.usage_seconds() for g in groups) - sum(baseline)
        result.steps = steps
        progress(
            f"[fig5] {layout.label}: {result.cpu_seconds:.1f} CPU s over {steps} steps "
            f"({result.cpu_seconds_per_step * 1e3:.1f} ms/step), "
            f"{result.deadline_misses} deadline misses"
        )
        return result
    finally:
        for child in children:
            if child.poll() is None:
                child.kill()
                child.wait()
        for group in groups:
            group.close()
        node.close()


def run_bench(
    resources: ResourceModel,
    steps: int = 200,
    horizon: int = 20,
    progress: Callable[[str], None] = print,
    layouts: Sequence[Layout] = LAYOUTS,
) -> dict[str, BenchConfiguration]:
    """Run each layout in turn; return them by name."""
    return {
        layout.name: run_layout(layout, resources, steps, horizon, progress) for layout in layouts
    }


if __name__ == "__main__":
    from fleet_app.experiment.figures import scheduling_ratio
    from fleet_app.experiment.record import ExperimentRecord

    bench = run_bench(ResourceModel(), steps=int(sys.argv[1]) if len(sys.argv) > 1 else 200)
    print(json.dumps(scheduling_ratio(ExperimentRecord(scheduling_bench=bench)), indent=2))

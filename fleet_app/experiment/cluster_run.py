"""`fleet experiment --cluster`: the paper's experiment with the operator's pods flying the swarm.

What runs where (no local scheduler anywhere in this path):

* the **cluster**: the local control plane and its real kubelet node (`fleet cluster up`,
  issue 10's namespace holder); the chart installed with helm
  (`deploy/local-cluster/values-local.yaml`): the operator, the proxy and the planner pods from
  this checkout's image on the real node, and the Fleet. The operator's CNMPC pods fly.
* the **robots**: `fleet sim` in their own network namespace, joined by the veth to the
  cluster's namespace (given as ``/proc/<holder>/ns/net``), reaching the proxy pod where a robot
  reaches a hostPort: the node's end of the veth, port 9000 (the pods share the node's
  network); every packet through the emulated link;
* the **mission**, through the planner pod over ROS 2: ``/fleet/mission/desired_agents`` and
  ``/fleet/mission/command`` (takeoff, land) published by this process, in the cluster's
  namespace (a client of the chart's discovery server on the node, the pods' domain 0); the
  planner patches the Fleet, the operator re-partitions (make-before-break), and the
  planner's own crossing moves the agents;
* the **record**: tracking error against the references the planner publishes, the proxy's
  measured delays, each CNMPC pod's CPU from its container's ``cpuacct`` cgroup against its
  ``/fleet/controller_status`` solve times; migrations from the Fleet's status.
"""

from __future__ import annotations

import base64
import itertools
import json
import logging
import math
import os
import re
import signal
import subprocess
import threading
import time
import urllib.request
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import Any

import urllib3
import yaml
from kubernetes import client as kube_client
from kubernetes import config as kube_config
from kubernetes.client.exceptions import ApiException

from cnmpc_fleet.contracts import (
    API_GROUP,
    API_VERSION,
    DESIRED_AGENTS_TOPIC,
    FLEET_LABEL,
    MISSION_ANNOTATION,
    MISSION_COMMAND_TOPIC,
    PLURAL,
    instance_id,
)
from cnmpc_fleet.ros.msgs import String, UInt32
from cnmpc_fleet.ros.transport import DEFAULT, Publisher, Transport, open_transport
from cnmpc_fleet.spec.parse import parse_spec, spec_to_dict
from fleet_app.demo.scheduler import Handover
from fleet_app.experiment.recorder import ExperimentRecorder, Watched
from fleet_app.experiment.robotnet import RobotNetConfig, RobotNetwork
from fleet_app.experiment.run import (
    DRIVER_METRIC,
    ROBOTS_TIMEOUT,
    ExperimentError,
    ExperimentSettings,
    _check_sim,
    _finish,
    _sim_argv,
    stop_sim,
)
from fleet_app.experiment.scheduling_bench import run_bench
from local_cluster import cpu_weights, image, local, node_discovery
from local_cluster import node as real_node
from local_cluster.handle import KubeCluster

LOG = logging.getLogger("fleet.experiment.cluster")
ROOT = Path(__file__).resolve().parents[2]
CHART = ROOT / "charts" / "cnmpc-fleet"
LOCAL_VALUES = ROOT / "deploy" / "local-cluster" / "values-local.yaml"
RELEASE = "exp"
FLEET = "experiment"
NAMESPACE = "fleets"
PROXY_PORT = 9000
"""the proxy pod's UDP port on the node (chart: FLEET_PROXY_LISTEN 0.0.0.0:9000)"""
PROXY_METRICS = f"http://{real_node.NODE_IP}:9100/metrics"
"""the proxy pod's /metrics on the node's host network (chart: FLEET_PROXY_METRICS)"""
POLL_PERIOD = 1.0
LOOP_PERIOD = 0.1
DRIVERS_AFTER_KILL_S = 1.0
"""When the drivers are read after ``--kill-driver-at``: long after the proxy's instance
failover (0.15 s), long before the killed container is restarted and solving again."""
INSTALL_TIMEOUT = 600.0


def local_fleet_spec() -> dict[str, Any]:
    """The Fleet spec of values-local.yaml: what the one-node local cluster needs."""
    values = yaml.safe_load(LOCAL_VALUES.read_text())
    return dict(values["fleet"]["spec"])


def fleet_values(settings: ExperimentSettings, resources: dict[str, Any] | None) -> dict[str, Any]:
    """The helm values beside values-local.yaml: the Fleet's spec, the planner's crossing.

    The ``pods`` settings values-local.yaml gives win over the spec's (the real node; no
    cluster DNS there, so a spec default must not pick the pods' DDS discovery); the Eq. 1-2
    constants are values-local.yaml's too unless ``resources`` gives them.
    """
    local = local_fleet_spec()
    spec = spec_to_dict(settings.spec)
    spec["agents"] = settings.mission.schedule[0]
    spec["pods"] = {**spec.get("pods", {}), **local["pods"]}
    if settings.spec.replicas > 1:
        # On the host network every replica of a controller needs the same hostPort, so the
        # one node fits one; on the node's bridge each replica has its own IP (hot standby).
        spec["pods"]["network"] = "pod"
    spec["resources"] = resources if resources is not None else dict(local["resources"])
    cross_every = settings.mission.phase_seconds / 5
    return {
        "fleet": {"create": True, "name": FLEET, "spec": spec},
        "planner": {"crossEvery": round(cross_every, 3)},
        "operator": {"adaptive": settings.spec.adaptive.enabled},
    }


def parse_controller_args(args: list[str]) -> tuple[str, tuple[int, ...], int] | None:
    """Return (controller, agents, generation) from a CNMPC container's args, or None."""
    found: dict[str, str] = {}
    for flag, value in itertools.pairwise(args):
        if flag in ("--controller", "--agent-ids", "--generation"):
            found[flag] = value
    if len(found) != 3:
        return None
    agents = tuple(int(a) for a in found["--agent-ids"].split(",") if a.strip())
    return found["--controller"], agents, int(found["--generation"])


def cpu_cores(quantity: str | None) -> float:
    """Return a Kubernetes CPU quantity (``500m``, ``1``, ``1.5``) in cores; 0 when unset."""
    if not quantity:
        return 0.0
    text = str(quantity)
    return float(text[:-1]) / 1000 if text.endswith("m") else float(text)


def handover_from_status(status: dict[str, Any], seconds: float) -> Handover:
    """The Fleet status's controllers as a `Handover` (what the checks and figures take)."""
    controllers = {
        str(c["name"]): (tuple(int(a) for a in c.get("agents", [])), int(c.get("generation", 0)))
        for c in status.get("controllers") or []
    }
    return Handover(
        agents=int(status.get("agents", 0)),
        generation=int(status.get("assignmentGeneration", 0)),
        controllers=controllers,
        started=(),
        stopped=(),
        migrations=(),
        seconds=seconds,
    )


def settled(status: dict[str, Any] | None, agents: int) -> bool:
    """True when the Fleet's status says ``agents`` agents are flown by ready controllers."""
    if not status or int(status.get("agents", -1)) != agents:
        return False
    entries = status.get("controllers") or []
    return bool(entries) and all(
        int(e.get("readyReplicas", 0)) >= int(e.get("replicas", 1)) for e in entries
    )


def airborne_since(annotations: dict[str, str]) -> float | None:
    """The planner's take-off time (wall clock [s]) from the Fleet's mission annotation."""
    text = annotations.get(MISSION_ANNOTATION)
    try:
        since = json.loads(text).get("airborneSince") if text else None
    except (ValueError, AttributeError):
        return None
    return float(since) if isinstance(since, int | float) else None


def aligned_start(airborne: float, now: float, step: float) -> float:
    """The first crossing step boundary of the planner at or after ``now`` (wall clock [s]).

    The planner times its crossing from its take-off (a step of ``planner.crossEvery``, the
    phase / 5), the mission from the moment the first count settled. Starting the mission on
    a step boundary puts every phase's end on one too: the phase's last second, where the
    arrival check looks, then lies a whole step after the last change of the references, not
    in the middle of a swap (1.5 m errors at the phase ends before).
    """
    if step <= 0 or now <= airborne:
        return max(now, airborne)
    return airborne + math.ceil((now - airborne) / step - 1e-9) * step


class _CpuOfPod:
    """A container's CPU seconds so far, read from its cpuacct cgroup on the node."""

    def __init__(self, root: Path, container_id: str) -> None:
        self.root, self.container_id = root, container_id
        self.path: Path | None = None

    def __call__(self) -> float:
        if self.path is None:
            found = list(self.root.rglob(self.container_id))
            if not found:
                raise FileNotFoundError(self.container_id)
            self.path = found[0] / "cpuacct.usage"
        return int(self.path.read_text()) / 1e9


class ClusterWatch:
    """Polls the Fleet and its CNMPC pods once a second; feeds the recorder new pods.

    Through one kept-alive API client, not ``kubectl``: two kubectl processes a second (a Go
    binary started, the kubeconfig read, a TLS handshake each) cost the host about 40-80 ms of
    CPU apiece, a tenth of a core on the 2-core machine the pods fly on."""

    def __init__(self, cluster: KubeCluster, recorder: ExperimentRecorder) -> None:
        self.cluster, self.recorder = cluster, recorder
        new_client: Any = kube_config.new_client_from_config
        self._api: Any = new_client(config_file=str(cluster.kubeconfig))
        self.status: dict[str, Any] | None = None
        self.annotations: dict[str, str] = {}
        self.pods: list[dict[str, Any]] = []
        self.errors = 0
        self._seen: set[str] = set()
        self.cgroups = (
            Path("/sys/fs/cgroup/cpuacct") / real_node.cgroup_root(cluster.info.state_dir)[1:]
        )
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)

    def start(self) -> None:
        self.poll()
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=10)
        self._api.close()

    def _loop(self) -> None:
        while not self._stop.wait(POLL_PERIOD):
            self.poll()

    def poll(self) -> None:
        try:
            fleet: Any = kube_client.CustomObjectsApi(self._api).get_namespaced_custom_object(
                API_GROUP, API_VERSION, NAMESPACE, PLURAL, FLEET
            )
            response: Any = kube_client.CoreV1Api(self._api).list_namespaced_pod(
                NAMESPACE, label_selector=f"{FLEET_LABEL}={FLEET}", _preload_content=False
            )
            pods = json.loads(response.data)  # the API's own JSON, as kubectl prints it
        except (ApiException, urllib3.exceptions.HTTPError, json.JSONDecodeError, OSError):
            self.errors += 1
            LOG.warning("cannot read the Fleet or its pods", exc_info=True)
            return
        self.status = fleet.get("status") or {}
        self.annotations = dict(fleet.get("metadata", {}).get("annotations") or {})
        self.pods = list(pods.get("items", []))
        for pod in self.pods:
            self._watch_pod(pod)

    def _watch_pod(self, pod: dict[str, Any]) -> None:
        name = pod["metadata"]["name"]
        statuses = pod.get("status", {}).get("containerStatuses") or []
        if name in self._seen or not statuses or not statuses[0].get("containerID"):
            return
        container = pod["spec"]["containers"][0]
        parsed = parse_controller_args([str(a) for a in container.get("args", [])])
        if parsed is None:
            return
        self._seen.add(name)
        controller, agents, generation = parsed
        limit = cpu_cores(container.get("resources", {}).get("limits", {}).get("cpu"))
        container_id = str(statuses[0]["containerID"]).removeprefix("containerd://")
        self.recorder.watch(
            Watched(controller, generation, agents, _CpuOfPod(self.cgroups, container_id), limit)
        )


def _install(cluster: KubeCluster, values: dict[str, Any], out: Path, progress: Any) -> None:
    values_file = out / "helm-values.yaml"
    values_file.write_text(yaml.safe_dump(values, sort_keys=False))
    progress(f"helm install {RELEASE} (values {values_file})")
    cluster.helm(
        "upgrade",
        "--install",
        RELEASE,
        str(CHART),
        "-n",
        NAMESPACE,
        "--create-namespace",
        "-f",
        str(LOCAL_VALUES),
        "-f",
        str(values_file),
        timeout=INSTALL_TIMEOUT,
    )
    # Not `helm --wait`: helm 4 waits for the Fleet's Ready condition too, which needs the
    # robots' odometry, and the robots start only once the proxy runs.
    deployments = [f"{FLEET}-discovery"] + [
        f"{RELEASE}-{c}" for c in ("operator", "proxy", "planner")
    ]
    for deployment in deployments:
        cluster.kubectl(
            "rollout",
            "status",
            f"deployment/{deployment}",
            "-n",
            NAMESPACE,
            f"--timeout={int(INSTALL_TIMEOUT)}s",
            timeout=INSTALL_TIMEOUT + 60,
        )


def _link_key(cluster: KubeCluster, key_file: Path) -> None:
    secret = cluster.kubectl_json("get", "secret", f"{RELEASE}-link-key", "-n", NAMESPACE)
    key = base64.b64decode(secret["data"]["link.key"]).decode().strip()
    key_file.unlink(missing_ok=True)
    with os.fdopen(os.open(key_file, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600), "w") as f:
        f.write(key + "\n")


def _image_on_node(cluster: KubeCluster, archive: Path | None, progress: Any) -> None:
    """Import this checkout's image build (or ``archive``, another build) into the node."""
    if archive is None:
        key = image.build_key(ROOT)
        archive = image.archive_path(key)
        if not archive.exists():
            raise ExperimentError(
                f"the image of this checkout (inputs {key[:16]}) is not built: run `fleet image "
                "build` (`make image`) first, or pass --image-archive"
            )
    elif not archive.is_file():
        raise ExperimentError(f"--image-archive {archive}: no such file")
    else:
        key = archive.stem.removeprefix("cnmpc-fleet-")
    reference = image.image_reference()
    progress(f"image {reference} from {archive} on the node")
    local.ensure_image(
        archive, reference, image.marker_reference(reference, key), cluster.info.state_dir
    )


def run_cluster_experiment(
    settings: ExperimentSettings,
    progress: Callable[[str], None],
    *,
    resources: dict[str, Any] | None = None,
    state_dir: Path | None = None,
    keep_cluster: bool = False,
    image_archive: Path | None = None,
) -> dict[str, Any]:
    """Install the chart, fly the mission through the planner pod, bench, figures, checks."""
    mission = settings.mission
    mission.validate()
    settings.link.validate()
    out = settings.out_dir
    out.mkdir(parents=True, exist_ok=True)
    load_at_start = os.getloadavg()
    info = local.up(state_dir, progress=progress)  # this process joins the cluster's namespace
    cluster = KubeCluster(info)
    handovers: list[tuple[float, Handover]] = []
    killed: dict[str, Any] | None = None
    recorder: ExperimentRecorder | None = None
    watch: ClusterWatch | None = None
    transport: Transport | None = None
    sim: subprocess.Popen[bytes] | None = None
    robots_group: cpu_weights.CpuGroup | None = None
    weights: dict[str, int | None] = {}
    robots_netns = f"fleet-robots-{uuid.uuid4().hex[:4]}"
    values = fleet_values(settings, resources)
    fleet_resources = parse_spec(values["fleet"]["spec"]).resources  # the limits the pods get
    try:
        _image_on_node(cluster, image_archive, progress)
        _install(cluster, values, out, progress)
        key_file = out / "link.key"
        _link_key(cluster, key_file)
        robots_group = cpu_weights.group(info.state_dir, "robots", os.nice(0))
        net_config = RobotNetConfig(
            name=robots_netns,
            cluster_netns=f"/proc/{info.holder}/ns/net",
            profile=settings.link,
            cpu_group=cpu_weights.apply(robots_group),
        )
        weights = _weights(info.state_dir)
        progress(f"CPU weights (cpu.shares): {json.dumps(weights)}")
        with node_discovery.client_environment():  # where the pods meet: the node's server
            transport = open_transport("experiment_mission")
        recorder = ExperimentRecorder(transport, mission, follow_references=True)
        watch = ClusterWatch(cluster, recorder)
        with RobotNetwork(net_config) as net:
            proxy = f"{net_config.cluster_address}:{PROXY_PORT}"
            progress(
                f"robots' namespace {net_config.name}: proxy pod at {proxy} (the node's end of "
                f"the veth), link {json.dumps(settings.link.as_dict())}"
            )
            try:
                sim = net.popen(
                    _sim_argv(settings, proxy, key_file),
                    stdout=(out / "sim.log").open("wb"),
                    stderr=subprocess.STDOUT,
                )
                _wait_for_robots(sim, recorder, out / "sim.log")
                watch.start()
                handovers, killed = _fly(settings, transport, recorder, watch, sim, progress)
            finally:
                if sim is not None:
                    stop_sim(sim)
                watch.close()
                recorder.close()
        link_stats = net.link_stats
    finally:
        if robots_group is not None:
            cpu_weights.remove(robots_group)
        if transport is not None:
            transport.close()
        _collect_logs(cluster, out)
        cluster.helm("uninstall", RELEASE, "-n", NAMESPACE, "--wait", check=False, timeout=300)
        if info.started and not keep_cluster:
            progress("stopping the cluster this run started")
            local.down(info.state_dir)
    bench = {}
    if settings.bench_steps:
        progress("Fig. 5 bench: 3 x 7 against 1 x 21, each controller in its cgroup")
        bench = run_bench(
            settings.spec.resources, settings.bench_steps, settings.spec.nmpc.horizon, progress
        )
    load = {"start": list(load_at_start), "end": list(os.getloadavg())}
    extra = {"load_average": load, "cpu_weights": weights, "robots_namespace": robots_netns}
    return _finish(
        settings,
        recorder,
        handovers,
        bench,
        link_stats,
        progress,
        killed=killed,
        extra=extra,
        limits=fleet_resources,
    )


def _weights(state_dir: Path) -> dict[str, int | None]:
    """Each part's ``cpu.shares`` as the kernel holds it now (None: no such cgroup)."""
    nice = os.nice(0)
    return {
        role: cpu_weights.shares_of(cpu_weights.group(state_dir, role, nice))
        for role in cpu_weights.ROLES
    }


def _collect_logs(cluster: KubeCluster, out: Path) -> None:
    """Keep every pod's log of the release (the operator's decisions, the proxy's counters)."""
    logs = out / "pod-logs"
    logs.mkdir(exist_ok=True)
    result = cluster.kubectl("get", "pods", "-n", NAMESPACE, "-o", "name", check=False)
    for name in result.stdout.split():
        text = cluster.kubectl("logs", name, "-n", NAMESPACE, "--all-containers", check=False)
        (logs / f"{name.removeprefix('pod/')}.log").write_text(text.stdout + text.stderr)


def _wait_for_robots(sim: subprocess.Popen[bytes], recorder: ExperimentRecorder, log: Path) -> None:
    deadline = time.monotonic() + ROBOTS_TIMEOUT
    while recorder.first_odometry_stamp is None:
        _check_sim(sim, log)
        if time.monotonic() > deadline:
            raise ExperimentError(
                f"no odometry from the swarm through the proxy pod after {ROBOTS_TIMEOUT:.0f} s; "
                f"{log}"
            )
        time.sleep(0.1)


def _fly(
    settings: ExperimentSettings,
    transport: Transport,
    recorder: ExperimentRecorder,
    watch: ClusterWatch,
    sim: subprocess.Popen[bytes],
    progress: Callable[[str], None],
) -> tuple[list[tuple[float, Handover]], dict[str, Any] | None]:
    """Drive the planner pod: desired agents per phase, takeoff, land; note each settled change
    (and SIGKILL the instance driving agent 1 at ``kill_driver_at``, if set)."""
    mission = settings.mission
    desired = transport.publisher(DESIRED_AGENTS_TOPIC, UInt32, DEFAULT)
    command = transport.publisher(MISSION_COMMAND_TOPIC, String, DEFAULT)
    log = settings.out_dir / "sim.log"
    first = mission.schedule[0]
    progress(f"phase 0: desired_agents {first}, takeoff (the operator's pods start)")
    asked = time.monotonic()
    deadline = asked + settings.ready_timeout
    while not settled(watch.status, first):
        desired.publish(UInt32(first))
        command.publish(String("takeoff"))
        _check_sim(sim, log)
        if time.monotonic() > deadline:
            raise ExperimentError(
                f"the Fleet did not settle at {first} agents in {settings.ready_timeout:.0f} s: "
                f"status {json.dumps(watch.status)[:600]}"
            )
        time.sleep(1.0)
    assert watch.status is not None
    settled_after = time.monotonic() - asked
    start = _aligned_mission_start(settings, watch, desired, command, progress)
    recorder.start(start)
    handovers = [(0.0, handover_from_status(watch.status, settled_after))]
    applied, pending_since = 0, 0.0
    next_progress = next_publish = 0.0
    killed: dict[str, Any] | None = None
    while (now := recorder.mission_time()) < mission.duration:
        phase = mission.phase(now)
        if phase > applied and applied == len(handovers) - 1:
            applied, pending_since = applied + 1, time.monotonic()
            progress(
                f"phase {applied}: desired_agents {mission.schedule[applied]} at t={now:.1f} s"
            )
            next_publish = 0.0
        if applied == len(handovers) and settled(watch.status, mission.schedule[applied]):
            assert watch.status is not None
            seconds = time.monotonic() - pending_since
            handovers.append((recorder.mission_time(), handover_from_status(watch.status, seconds)))
            progress(f"  {mission.schedule[applied]} agents settled after {seconds:.1f} s")
        if now >= next_publish:  # repeated: a sample lost on the way costs a second, not a phase
            desired.publish(UInt32(mission.schedule[applied]))
            if mission.landing(now):
                command.publish(String("land"))
            next_publish = now + 1.0
        if now >= next_progress:
            controllers = len((watch.status or {}).get("controllers") or [])
            progress(f"mission t={now:5.1f} s: {controllers} controllers")
            next_progress = now + 5.0
        kill_at = settings.kill_driver_at
        if kill_at is not None and killed is None and now >= kill_at:
            killed = _kill_driver(watch, now, progress)
        if killed is not None:
            _note_drivers_after_kill(killed, now)
        _check_sim(sim, log)
        time.sleep(LOOP_PERIOD)
    _finish_pending(settings, recorder, watch, desired, handovers, applied, pending_since, progress)
    if killed is not None:
        killed["drivers_at_end"], killed["proxy_failovers"] = _drivers()
        killed.setdefault("drivers_after_kill", killed["drivers_at_end"])
    return handovers, killed


def _note_drivers_after_kill(killed: dict[str, Any], now: float) -> None:
    """Note once, `DRIVERS_AFTER_KILL_S` after the kill, which instance drives each agent."""
    due = now >= killed["mission_time"] + DRIVERS_AFTER_KILL_S
    if due and "drivers_after_kill" not in killed:
        killed["drivers_after_kill"] = _drivers()[0]


FAILOVERS_METRIC = re.compile(r"^fleet_proxy_instance_failovers_total (\d+)", re.MULTILINE)


def _drivers() -> tuple[dict[int, str], int]:
    """The instance the proxy pod forwards for each agent, and its failovers so far."""
    with urllib.request.urlopen(PROXY_METRICS, timeout=5) as response:
        text = response.read().decode()
    found = FAILOVERS_METRIC.search(text)
    drivers = {int(a): i for a, i in DRIVER_METRIC.findall(text)}
    return drivers, int(found.group(1)) if found else 0


def _kill_driver(
    watch: ClusterWatch, now: float, progress: Callable[[str], None]
) -> dict[str, Any]:
    """SIGKILL every process of the CNMPC pod the proxy pod forwards for agent 1.

    The driving instance comes from the proxy's ``/metrics``; its pod is the one whose name
    ends in that instance id; its processes are its container cgroup's (on the node). The
    kubelet restarts the container afterwards (the pod stays): meanwhile the warm replica
    drives.
    """
    drivers, _ = _drivers()
    driving = drivers.get(1, "")
    live = [p for p in watch.pods if not p["metadata"].get("deletionTimestamp")]
    victims = [p for p in live if driving and instance_id(p["metadata"]["name"]) == driving]
    if len(victims) != 1:
        raise ExperimentError(
            f"--kill-driver-at: no pod of instance {driving!r} driving agent 1 "
            f"(drivers {drivers}, pods {[p['metadata']['name'] for p in live]})"
        )
    victim = victims[0]
    args = [str(a) for a in victim["spec"]["containers"][0].get("args", [])]
    parsed = parse_controller_args(args)
    assert parsed is not None
    controller, agents, _ = parsed
    replicas = [
        p
        for p in live
        if parse_controller_args([str(a) for a in p["spec"]["containers"][0].get("args", [])])
        == parsed
    ]
    if len(replicas) < 2:
        raise ExperimentError(
            f"--kill-driver-at: {controller} has no standby replica to fail over to "
            f"({len(replicas)} pod(s)); run with --replicas 2"
        )
    statuses = victim.get("status", {}).get("containerStatuses") or []
    container_id = str(statuses[0]["containerID"]).removeprefix("containerd://")
    (cgroup,) = list(watch.cgroups.rglob(container_id))
    pids = [int(pid) for pid in (cgroup / "cgroup.procs").read_text().split()]
    for pid in pids:
        os.kill(pid, signal.SIGKILL)
    name = victim["metadata"]["name"]
    progress(f"t={now:.1f} s: SIGKILLed pod {name} ({controller}#{driving}, pids {pids})")
    return {
        "mission_time": round(now, 3),
        "controller": controller,
        "instance": driving,
        "pod": name,
        "agents": list(agents),
    }


ANNOTATION_TIMEOUT = 10.0
"""How long to wait for the planner's take-off time in the Fleet's annotation."""


def _aligned_mission_start(
    settings: ExperimentSettings,
    watch: ClusterWatch,
    desired: Publisher[UInt32],
    command: Publisher[String],
    progress: Callable[[str], None],
) -> float:
    """Wait for the planner's next crossing step boundary (`aligned_start`); return it."""
    step = round(settings.mission.phase_seconds / 5, 3)  # the chart's planner.crossEvery
    first = settings.mission.schedule[0]
    deadline = time.monotonic() + ANNOTATION_TIMEOUT
    while (airborne := airborne_since(watch.annotations)) is None:
        if time.monotonic() > deadline:
            progress("the planner's take-off time is not in the Fleet: the mission starts now")
            return time.time()
        desired.publish(UInt32(first))
        command.publish(String("takeoff"))
        time.sleep(0.5)
    start = aligned_start(airborne, time.time(), step)
    progress(f"mission time 0 at the planner's next crossing step ({start - time.time():.1f} s)")
    while (left := start - time.time()) > 0:
        desired.publish(UInt32(first))
        command.publish(String("takeoff"))
        time.sleep(min(left, 1.0))
    return start


def _finish_pending(
    settings: ExperimentSettings,
    recorder: ExperimentRecorder,
    watch: ClusterWatch,
    desired: Publisher[UInt32],
    handovers: list[tuple[float, Handover]],
    applied: int,
    pending_since: float,
    progress: Callable[[str], None],
) -> None:
    """Wait (up to the ready timeout) for a change asked for but not settled in its phase.

    It is recorded at the mission time it settled, after its phase: the checks then say the
    phase was not flown (too slow a hand-over), and the record still shows what happened.
    """
    if len(handovers) > applied:
        return
    count = settings.mission.schedule[applied]
    progress(f"the mission ended before {count} agents settled; waiting for it")
    deadline = time.monotonic() + settings.ready_timeout
    while time.monotonic() < deadline:
        if settled(watch.status, count):
            seconds = time.monotonic() - pending_since
            handovers.append(
                (recorder.mission_time(), handover_from_status(watch.status or {}, seconds))
            )
            progress(f"  {count} agents settled after {seconds:.1f} s (after its phase)")
            return
        desired.publish(UInt32(count))
        time.sleep(1.0)
    progress(f"  {count} agents never settled in {settings.ready_timeout:.0f} s")

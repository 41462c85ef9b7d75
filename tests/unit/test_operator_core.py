"""The operator's pure core: desired objects, drift detection, generations, one reconcile."""

from __future__ import annotations

from typing import Any

from cnmpc_fleet.spec.model import FleetSpec
from fleet_operator.capacity import NodeCapacity, node_capacity, parse_quantity
from fleet_operator.desired import FleetRef, desired_objects, kube_quantities
from fleet_operator.diff import changes, covers, key_of
from fleet_operator.generations import next_generations
from fleet_operator.plan import make_plan
from fleet_operator.reconcile import ClusterView, reconcile
from fleet_operator.resources import Quantities

FLEET = FleetRef("demo", "default")
NODES = [
    node_capacity("big", {"cpu": "32", "memory": "460Gi"}),
    node_capacity("small", {"cpu": "4", "memory": "8Gi"}),
]


def live_from(objects: list[dict[str, Any]], ready: bool = True) -> dict[Any, Any]:
    live = {}
    for manifest in objects:
        copy = {**manifest, "metadata": {**manifest["metadata"], "generation": 1}}
        if manifest["kind"] == "Deployment" and ready:
            copy["status"] = {
                "observedGeneration": 1,
                "replicas": 1,
                "readyReplicas": 1,
                "updatedReplicas": 1,
            }
        live[key_of(manifest)] = copy
    return live


def test_quantities_render_canonically_and_parse_back() -> None:
    assert kube_quantities(Quantities(2000, 512)) == {"cpu": "2", "memory": "512Mi"}
    assert kube_quantities(Quantities(650, 256)) == {"cpu": "650m", "memory": "256Mi"}
    assert parse_quantity("650m") * 1000 == 650
    assert NODES[0] == NodeCapacity("big", 32000, 460 * 1024)


def test_one_deployment_and_service_per_controller() -> None:
    spec = FleetSpec(agents=10, agent_max=7)
    plan = make_plan(spec)
    objects = desired_objects(FLEET, spec, plan, {"cnmpc-1": 1, "cnmpc-2": 1})
    assert sorted(key_of(o) for o in objects) == [
        ("Deployment", "demo-cnmpc-1"),
        ("Deployment", "demo-cnmpc-2"),
        ("Service", "demo-cnmpc-1"),
        ("Service", "demo-cnmpc-2"),
    ]
    deployment = objects[0]
    assert deployment["spec"]["strategy"]["rollingUpdate"] == {"maxSurge": 1, "maxUnavailable": 0}
    args = deployment["spec"]["template"]["spec"]["containers"][0]["args"]
    assert args[args.index("--agent-ids") + 1] == "1,2,3,4,5"
    assert args[args.index("--http") + 1] == "$(POD_IP):18002"  # where the kubelet probes
    env_names = {
        e["name"] for e in deployment["spec"]["template"]["spec"]["containers"][0].get("env", [])
    }
    assert not env_names & {"FLEET_NAME", "FLEET_NAMESPACE"}  # nothing reads them
    assert args[args.index("--nmpc-sampling-time") + 1] == "0.1"


def test_covers_ignores_defaults_but_sees_drift_and_quantity_forms() -> None:
    desired = {"spec": {"replicas": 1, "template": {"resources": {"cpu": "1000m"}}}}
    assert covers(
        {"spec": {"replicas": 1, "paused": False, "template": {"resources": {"cpu": "1"}}}}, desired
    )
    assert not covers({"spec": {"replicas": 2, "template": {"resources": {"cpu": "1"}}}}, desired)
    assert not covers({"spec": {"replicas": 1, "template": {"resources": {"cpu": "2"}}}}, desired)


def test_changes_apply_missing_and_delete_surplus() -> None:
    spec = FleetSpec(agents=3)
    objects = desired_objects(FLEET, spec, make_plan(spec), {"cnmpc-1": 1})
    live = live_from(objects)
    live[("Service", "demo-cnmpc-9")] = {"kind": "Service", "metadata": {"name": "demo-cnmpc-9"}}
    del live[("Deployment", "demo-cnmpc-1")]
    step = changes(objects, live)
    assert [key_of(o) for o in step.apply] == [("Deployment", "demo-cnmpc-1")]
    assert step.delete == (("Service", "demo-cnmpc-9"),)


def test_generations_move_only_for_changed_controllers() -> None:
    first = next_generations(0, {}, {"cnmpc-1": [1, 2, 3]})
    assert (first.fleet, first.per_controller) == (1, {"cnmpc-1": 1})
    same = next_generations(1, {"cnmpc-1": ([1, 2, 3], 1)}, {"cnmpc-1": [1, 2, 3]})
    assert (same.fleet, same.per_controller) == (1, {"cnmpc-1": 1})
    grow = next_generations(
        1,
        {"cnmpc-1": ([1, 2, 3, 4, 5, 6, 7], 1)},
        {"cnmpc-1": [1, 2, 3, 4, 5, 6, 7], "cnmpc-2": [8]},
    )
    assert grow.per_controller == {"cnmpc-1": 1, "cnmpc-2": 2}


def test_reconcile_is_idempotent_once_converged() -> None:
    raw = {"agents": 10, "agentMax": 7}
    first = reconcile(FLEET, raw, 1, {}, ClusterView(live={}, nodes=NODES), "t0")
    assert len(first.changes.apply) == 4
    live = live_from(list(first.changes.apply))
    second = reconcile(FLEET, raw, 1, first.status, ClusterView(live=live, nodes=NODES), "t1")
    assert second.changes.apply == () and second.changes.delete == ()
    ready = next(c for c in second.status["conditions"] if c["type"] == "Ready")
    assert ready["status"] == "True" and ready["lastTransitionTime"] == "t1"
    third = reconcile(FLEET, raw, 1, second.status, ClusterView(live=live, nodes=NODES), "t2")
    assert third.status == second.status


def test_surplus_controllers_wait_for_the_new_owner_to_be_ready() -> None:
    raw7 = {"agents": 7, "agentMax": 7}
    raw10 = {"agents": 10, "agentMax": 7}
    big = reconcile(FLEET, raw10, 1, {}, ClusterView(live={}, nodes=NODES), "t0")
    live = live_from(list(big.changes.apply))
    shrink = reconcile(FLEET, raw7, 2, big.status, ClusterView(live=live, nodes=NODES), "t1")
    assert shrink.changes.delete == ()  # agents 6, 7 move to cnmpc-1 first
    # cnmpc-1 rolls to its other host port (fleet_operator.ports); its Service follows.
    assert [key_of(o) for o in shrink.changes.apply] == [
        ("Deployment", "demo-cnmpc-1"),
        ("Service", "demo-cnmpc-1"),
    ]
    rolled = live_from(list(shrink.changes.apply))
    live.update(rolled)
    done = reconcile(FLEET, raw7, 2, shrink.status, ClusterView(live=live, nodes=NODES), "t2")
    assert sorted(done.changes.delete) == [
        ("Deployment", "demo-cnmpc-2"),
        ("Service", "demo-cnmpc-2"),
    ]


def test_unsatisfiable_or_invalid_spec_changes_nothing_and_degrades() -> None:
    raw = {"agents": 4, "resources": {"cpuMin": 40, "cpuMax": 40, "cpuCap": 64}}
    outcome = reconcile(FLEET, raw, 3, {}, ClusterView(live={}, nodes=NODES), "t0")
    assert outcome.changes.apply == () and outcome.changes.delete == ()
    degraded = next(c for c in outcome.status["conditions"] if c["type"] == "Degraded")
    assert degraded["reason"] == "RequestsExceedNodeCapacity"
    long_name = FleetRef("x" * 60, "default")
    invalid = reconcile(long_name, {"agents": 1}, 1, {}, ClusterView(live={}), "t0")
    reason = next(c for c in invalid.status["conditions"] if c["type"] == "Degraded")
    assert reason["reason"] == "InvalidSpec" and "shorter Fleet name" in reason["message"]


def test_deployment_args_are_what_fleet_cnmpc_accepts() -> None:
    """The operator-to-controller contract: the container args parse into the same spec."""
    from cnmpc_node.cli import settings_from_args
    from fleet_app.cli.main import build_parser

    spec = FleetSpec(agents=10, agent_max=7)
    spec = parse_spec_with(spec, {"nmpc": {"horizon": 30, "rSafe": 0.6}})
    plan = make_plan(spec)
    deployment = desired_objects(FLEET, spec, plan, {"cnmpc-1": 4, "cnmpc-2": 4})[2]
    args = deployment["spec"]["template"]["spec"]["containers"][0]["args"]
    settings = settings_from_args(build_parser().parse_args(args))
    assert settings.controller == "cnmpc-2"
    assert settings.agents == (6, 7, 8, 9, 10)
    assert settings.generation == 4
    assert settings.spec.nmpc == spec.nmpc


def parse_spec_with(spec: FleetSpec, changes: dict[str, Any]) -> FleetSpec:
    from cnmpc_fleet.spec.parse import parse_spec, spec_to_dict

    data = spec_to_dict(spec)
    for section, values in changes.items():
        data[section].update(values)
    return parse_spec(data)


def test_a_controller_handing_agents_over_waits_for_their_new_controller() -> None:
    """Growing 7 -> 10 moves agents 6, 7 from cnmpc-1 to a new cnmpc-2: cnmpc-1 keeps its old
    pods (which fly 6 and 7) until cnmpc-2 is ready, then rolls."""
    raw7 = {"agents": 7, "agentMax": 7}
    raw10 = {"agents": 10, "agentMax": 7}
    small = reconcile(FLEET, raw7, 1, {}, ClusterView(live={}, nodes=NODES), "t0")
    live = live_from(list(small.changes.apply))
    grow = reconcile(FLEET, raw10, 2, small.status, ClusterView(live=live, nodes=NODES), "t1")
    assert sorted(key_of(o) for o in grow.changes.apply) == [
        ("Deployment", "demo-cnmpc-2"),
        ("Service", "demo-cnmpc-2"),
    ]
    assert [c["agents"] for c in grow.status["controllers"]] == [[1, 2, 3, 4, 5], [6, 7, 8, 9, 10]]
    live.update(live_from(list(grow.changes.apply), ready=False))
    starting = reconcile(FLEET, raw10, 2, grow.status, ClusterView(live=live, nodes=NODES), "t2")
    assert starting.changes.apply == (), "cnmpc-2 not ready yet: cnmpc-1 keeps flying 6, 7"
    live.update(live_from(list(grow.changes.apply)))
    ready = reconcile(FLEET, raw10, 2, starting.status, ClusterView(live=live, nodes=NODES), "t3")
    # cnmpc-1 rolls, and its Service follows it to its other host port (fleet_operator.ports).
    rolled, service = ready.changes.apply
    assert key_of(rolled) == ("Deployment", "demo-cnmpc-1")
    assert key_of(service) == ("Service", "demo-cnmpc-1")
    assert rolled["metadata"]["annotations"]["cnmpc.io/agents"] == "1,2,3,4,5"


def test_each_cnmpc_pod_signs_as_its_own_instance() -> None:
    """Hot standby: the pod's name reaches the node as $FLEET_INSTANCE, whose commands then
    carry ``<controller>#<pod suffix>``; an id that cannot fit the wire is refused."""
    import pytest

    from cnmpc_fleet.spec.parse import SpecError
    from cnmpc_node.cli import settings_from_args
    from fleet_app.cli.main import build_parser

    spec = FleetSpec(agents=4, agent_max=4, replicas=2)
    deployment = desired_objects(FLEET, spec, make_plan(spec), {"cnmpc-1": 1})[0]
    assert deployment["spec"]["replicas"] == 2
    container = deployment["spec"]["template"]["spec"]["containers"][0]
    env = {e["name"]: e for e in container["env"]}
    assert env["FLEET_INSTANCE"]["valueFrom"]["fieldRef"]["fieldPath"] == "metadata.name"
    args = build_parser().parse_args(container["args"])
    pod = {"FLEET_INSTANCE": "demo-cnmpc-1-6d4cf56db6-x7k2q"}
    assert settings_from_args(args, pod).instance == "x7k2q"
    assert settings_from_args(args, {}).instance == ""
    args.instance = "a/b"
    with pytest.raises(SpecError, match="--instance"):
        settings_from_args(args, {})
    args.instance, args.controller = "abcdefgh", "c" * 30
    with pytest.raises(SpecError, match="over the 32 bytes"):
        settings_from_args(args, {})

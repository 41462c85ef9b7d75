"""The CNMPC pods' network, probe address, ports and placement (pure core, no cluster)."""

from __future__ import annotations

import copy
from typing import Any

import pytest

from cnmpc_fleet.spec.model import FleetSpec, PodSpec
from cnmpc_fleet.spec.parse import SpecError, parse_spec, spec_to_dict
from fleet_operator.desired import FleetRef, NamingError, desired_objects, http_port
from fleet_operator.diff import key_of
from fleet_operator.plan import make_plan
from fleet_operator.ports import rollouts

FLEET = FleetRef("demo", "default")


def spec_with(**pods: Any) -> FleetSpec:
    data = spec_to_dict(FleetSpec(agents=10, agent_max=7))
    data["pods"].update(pods)
    return parse_spec(data)


def objects_of(spec: FleetSpec, slots: dict[str, int] | None = None) -> dict[Any, Any]:
    plan = make_plan(spec)
    generations = {c.name: 1 for c in plan.controllers}
    return {key_of(o): o for o in desired_objects(FLEET, spec, plan, generations, slots)}


def pod_spec(objects: dict[Any, Any], name: str) -> dict[str, Any]:
    spec: dict[str, Any] = objects[("Deployment", name)]["spec"]["template"]["spec"]
    return spec


def test_probes_bind_the_pod_ip_the_kubelet_probes() -> None:
    """Regression: without --http the CNMPC bound 127.0.0.1:8080 and never became Ready."""
    from cnmpc_node.cli import settings_from_args
    from fleet_app.cli.main import build_parser

    for network in ("host", "pod"):
        pod = pod_spec(objects_of(spec_with(network=network)), "demo-cnmpc-1")
        container = pod["containers"][0]
        args = container["args"]
        address = args[args.index("--http") + 1]
        env = {e["name"]: e for e in container["env"]}
        assert env["POD_IP"]["valueFrom"]["fieldRef"]["fieldPath"] == "status.podIP"
        host, port = address.rsplit(":", 1)
        assert host == "$(POD_IP)"
        (declared,) = container["ports"]
        assert declared["containerPort"] == int(port)
        assert container["readinessProbe"]["httpGet"]["port"] == declared["name"]
        assert container["livenessProbe"]["httpGet"]["port"] == declared["name"]
        expanded = [a.replace("$(POD_IP)", "10.200.0.10") for a in args]
        settings = settings_from_args(build_parser().parse_args(expanded))
        assert (settings.http_host, settings.http_port) == ("10.200.0.10", int(port))


def test_host_network_gives_each_controller_its_own_node_ports() -> None:
    objects = objects_of(spec_with(network="host", httpPort=18000))
    ports = []
    for name in ("demo-cnmpc-1", "demo-cnmpc-2"):
        pod = pod_spec(objects, name)
        assert pod["hostNetwork"] is True
        assert pod["dnsPolicy"] == "ClusterFirstWithHostNet"
        (declared,) = pod["containers"][0]["ports"]
        assert declared["hostPort"] == declared["containerPort"]
        service = objects[("Service", name)]
        assert service["spec"]["ports"][0]["port"] == declared["containerPort"]
        ports.append(declared["containerPort"])
    assert ports == [18002, 18004]
    other_slot = pod_spec(objects_of(spec_with(), {"cnmpc-1": 1}), "demo-cnmpc-1")
    assert other_slot["containers"][0]["ports"][0]["containerPort"] == 18003


def test_pod_network_uses_one_port_and_no_host_network() -> None:
    objects = objects_of(spec_with(network="pod", httpPort=18000))
    for name in ("demo-cnmpc-1", "demo-cnmpc-2"):
        pod = pod_spec(objects, name)
        assert "hostNetwork" not in pod
        assert pod["containers"][0]["ports"][0] == {
            "name": "http-metrics",
            "containerPort": 18000,
            "protocol": "TCP",
        }


def test_node_selector_also_tolerates_the_same_named_taint() -> None:
    pod = pod_spec(objects_of(spec_with(nodeSelector="cnmpc-fleet.io/node=real")), "demo-cnmpc-1")
    assert pod["nodeSelector"] == {"cnmpc-fleet.io/node": "real"}
    assert pod["tolerations"] == [
        {"key": "cnmpc-fleet.io/node", "operator": "Equal", "value": "real", "effect": "NoSchedule"}
    ]
    default = pod_spec(objects_of(spec_with()), "demo-cnmpc-1")
    assert "nodeSelector" not in default and "tolerations" not in default


@pytest.mark.parametrize("bad", ["=x", "a=b,", "a b=c", "a"])
def test_bad_node_selector_is_refused_naming_the_field(bad: str) -> None:
    with pytest.raises(SpecError, match=r"pods\.nodeSelector"):
        spec_with(nodeSelector=bad)


def test_port_beyond_the_range_is_a_naming_error() -> None:
    pods = PodSpec(network="host", http_port=60000)
    with pytest.raises(NamingError, match=r"pods\.httpPort"):
        http_port(pods, "cnmpc-3000")


def live(objects: dict[Any, Any], state: str) -> dict[Any, Any]:
    """The objects as the apiserver shows them: rollout ``settled``, ``rolling``, ``stuck``
    or ``unready`` (rolled out, then its one pod lost its readiness)."""
    shown = copy.deepcopy(objects)
    for (kind, _), manifest in shown.items():
        manifest["metadata"]["generation"] = 2
        if kind != "Deployment":
            continue
        manifest["status"] = {
            "observedGeneration": 2,
            "replicas": 1 if state in ("settled", "unready") else 2,
            "updatedReplicas": 1,
            "readyReplicas": 0 if state == "unready" else 1,
        }
        if state == "stuck":
            manifest["status"]["conditions"] = [
                {"type": "Progressing", "status": "False", "reason": "ProgressDeadlineExceeded"}
            ]
    return shown


def test_a_rollout_moves_to_the_other_port_once_the_last_one_settled() -> None:
    """Make-before-break on one node: the surge pod never needs its predecessor's port."""
    spec = spec_with(network="host")
    plan = make_plan(spec)
    generations = {c.name: 1 for c in plan.controllers}
    moved = {**generations, "cnmpc-1": 2}
    settled = live(objects_of(spec), "settled")
    unchanged = rollouts(FLEET, spec, plan, generations, settled)
    assert (unchanged.slots, unchanged.waiting) == ({"cnmpc-1": 0, "cnmpc-2": 0}, frozenset())
    flipped = rollouts(FLEET, spec, plan, moved, settled)
    assert (flipped.slots, flipped.waiting) == ({"cnmpc-1": 1, "cnmpc-2": 0}, frozenset())
    rolling = rollouts(FLEET, spec, plan, moved, live(objects_of(spec), "rolling"))
    assert rolling.waiting == {"cnmpc-1"}, "a change waits while old and new pods both run"
    stuck = rollouts(FLEET, spec, plan, moved, live(objects_of(spec), "stuck"))
    assert (stuck.slots["cnmpc-1"], stuck.waiting) == (0, frozenset())
    unready = rollouts(FLEET, spec, plan, moved, live(objects_of(spec), "unready"))
    assert (unready.slots["cnmpc-1"], unready.waiting) == (1, frozenset()), (
        "a rolled-out pod that lost its readiness holds no change back (it is never stuck)"
    )
    on_pods = rollouts(FLEET, spec_with(network="pod"), plan, moved, settled)
    assert (on_pods.slots, on_pods.waiting) == ({}, frozenset())


def test_reconcile_holds_back_a_change_until_the_rollout_settled() -> None:
    from fleet_operator.reconcile import ClusterView, reconcile

    raw = {**spec_to_dict(spec_with()), "agents": 10}
    first = reconcile(FLEET, raw, 1, {}, ClusterView(live={}), "t0")
    shown = live({key_of(o): o for o in first.changes.apply}, "rolling")
    grown = reconcile(FLEET, {**raw, "agents": 11}, 2, first.status, ClusterView(shown), "t1")
    assert [key_of(o) for o in grown.changes.apply] == []
    for state in ("settled", "unready"):
        shown = live({key_of(o): o for o in first.changes.apply}, state)
        grown = reconcile(FLEET, {**raw, "agents": 11}, 2, first.status, ClusterView(shown), "t1")
        assert ("Deployment", "demo-cnmpc-1") in [key_of(o) for o in grown.changes.apply], state


def test_discovery_is_the_service_an_address_or_none() -> None:
    def discovery_env(spec: FleetSpec) -> list[dict[str, Any]]:
        container = pod_spec(objects_of(spec), "demo-cnmpc-1")["containers"][0]
        dds = ("ROS_DISCOVERY_SERVER", "FASTDDS_BUILTIN_TRANSPORTS")
        return [e for e in container["env"] if e["name"] in dds]

    udp_only = {"name": "FASTDDS_BUILTIN_TRANSPORTS", "value": "UDPv4"}
    assert discovery_env(spec_with()) == [
        {"name": "ROS_DISCOVERY_SERVER", "value": "demo-discovery.default.svc:11811"},
        udp_only,
    ]
    assert discovery_env(spec_with(discovery="10.200.0.10:11811")) == [
        {"name": "ROS_DISCOVERY_SERVER", "value": "10.200.0.10:11811"},
        udp_only,
    ]
    assert discovery_env(spec_with(discovery="loopback")) == []


@pytest.mark.parametrize("bad", ["", "10.0.0.1", "10.0.0.1:0", "host:123456", "-a:1", "a b:1"])
def test_a_bad_discovery_address_is_refused_naming_the_field(bad: str) -> None:
    with pytest.raises(SpecError, match=r"pods\.discovery"):
        spec_with(discovery=bad)

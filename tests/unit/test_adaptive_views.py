"""What the adaptive loop reads from the cluster and the in-place resizes it asks for."""

from __future__ import annotations

from typing import Any

from fleet_operator.adaptive import ROLLOUT, AdaptiveState, ControllerView
from fleet_operator.adaptive_views import controller_views, node_room, resize_patches
from fleet_operator.capacity import NodeCapacity

STATUS = {
    "controllers": [
        {
            "name": "cnmpc-1",
            "agents": [1, 2, 3, 4, 5],
            "generation": 2,
            "requests": {"cpu": "650m"},
            "limits": {"cpu": "1400m"},
        },
        {
            "name": "cnmpc-2",
            "agents": [6, 7],
            "generation": 3,
            "requests": {"cpu": "350m"},
            "limits": {"cpu": "1100m"},
        },
    ]
}


def pod(
    name: str, controller: str, node: str | None, request: str, limit: str, phase: str = "Running"
) -> dict[str, Any]:
    return {
        "metadata": {
            "name": name,
            "namespace": "fleets",
            "labels": {"cnmpc.io/fleet": "demo", "cnmpc.io/controller": controller},
        },
        "spec": {
            "nodeName": node,
            "containers": [
                {
                    "name": "cnmpc",
                    "resources": {"requests": {"cpu": request}, "limits": {"cpu": limit}},
                }
            ],
        },
        "status": {"phase": phase},
    }


PODS = [
    pod("demo-cnmpc-1-a", "cnmpc-1", "real-worker", "650m", "1400m"),
    pod("demo-cnmpc-2-a", "cnmpc-2", None, "350m", "1100m"),
    pod("old", "cnmpc-1", "real-worker", "3", "3", phase="Succeeded"),
]


def test_node_room_is_allocatable_minus_the_running_pods_requests() -> None:
    nodes = [NodeCapacity("real-worker", 2000, 8000), NodeCapacity("other", 4000, 8000)]
    assert node_room(PODS, nodes) == {"real-worker": 1350, "other": 4000}


def test_each_controller_is_seen_with_its_planned_limit_and_its_nodes_room() -> None:
    views = controller_views(STATUS, PODS, {"real-worker": 1350}, AdaptiveState())
    assert views == {
        "cnmpc-1": ControllerView(2, 5, 1400, 1350),
        "cnmpc-2": ControllerView(3, 2, 1100, None),
    }
    rolled = AdaptiveState(boosts={"cnmpc-1": 500}, mode=ROLLOUT)
    assert controller_views(STATUS, PODS, {}, rolled)["cnmpc-1"].limit_millicores == 900


def test_only_pods_off_their_planned_cpu_plus_boost_are_resized() -> None:
    assert resize_patches(STATUS, PODS, AdaptiveState()) == []
    patches = resize_patches(STATUS, PODS, AdaptiveState(boosts={"cnmpc-1": 500}))
    assert patches == [
        (
            "demo-cnmpc-1-a",
            {
                "spec": {
                    "containers": [
                        {
                            "name": "cnmpc",
                            "resources": {
                                "requests": {"cpu": "1150m"},
                                "limits": {"cpu": "1900m"},
                            },
                        }
                    ]
                }
            },
        )
    ]
    resized = [pod("demo-cnmpc-1-a", "cnmpc-1", "real-worker", "1150m", "1.9")]
    assert resize_patches(STATUS, resized, AdaptiveState(boosts={"cnmpc-1": 500})) == []
    assert resize_patches(STATUS, resized, AdaptiveState())[0][1]["spec"]["containers"][0][
        "resources"
    ]["limits"] == {"cpu": "1400m"}

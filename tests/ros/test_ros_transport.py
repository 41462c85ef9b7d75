"""Settings, QoS presets, `--ros-args` and declared parameters of the rclpy transport."""

from __future__ import annotations

import threading

import pytest
import rclpy
import ros_samples
from rcl_interfaces.srv import DescribeParameters, GetParameters
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from ros_helpers import Inbox, wait_until

from cnmpc_fleet.ros import msgs as m
from cnmpc_fleet.ros.transport import (
    DEFAULT,
    LATCHED,
    Durability,
    Parameter,
    Qos,
    Reliability,
    TransportSettings,
    domain_id_from,
    open_transport,
    split_ros_args,
)


def test_domain_id_comes_from_ros_domain_id() -> None:
    assert domain_id_from({}) == 0
    assert domain_id_from({"ROS_DOMAIN_ID": ""}) == 0
    assert domain_id_from({"ROS_DOMAIN_ID": "42"}) == 42
    for bad in ("-1", "233", "seven"):
        with pytest.raises(ValueError, match=r"ROS_DOMAIN_ID must be an integer in \[0, 232\]"):
            domain_id_from({"ROS_DOMAIN_ID": bad})
    assert TransportSettings.resolve("n", environ={"ROS_DOMAIN_ID": "9"}).domain_id == 9


def test_qos_presets_match_ros() -> None:
    assert Qos(Reliability.RELIABLE, Durability.VOLATILE, 10) == DEFAULT
    assert Qos(Reliability.RELIABLE, Durability.TRANSIENT_LOCAL, 1) == LATCHED
    with pytest.raises(ValueError, match="depth"):
        Qos(depth=0)


def test_ros_args_are_split_off_as_rclpy_does() -> None:
    argv = ["cnmpc", "--agents", "1", "--ros-args", "-r", "__ns:=/a", "--", "--generation", "2"]
    assert split_ros_args(argv) == (
        ["cnmpc", "--agents", "1", "--generation", "2"],
        ["-r", "__ns:=/a"],
    )
    assert split_ros_args(["plan", "--ros-args", "-p", "x:=1"]) == (["plan"], ["-p", "x:=1"])
    assert split_ros_args(["plan", "--", "x"]) == (["plan", "--", "x"], [])


@pytest.mark.dds
def test_round_trip_on_rclpy() -> None:
    with open_transport("rclpy_a") as a, open_transport("rclpy_b") as b:
        assert a.backend == "rclpy"
        inbox: Inbox[m.Odometry] = Inbox()
        b.subscribe("/uav7/odometry", m.Odometry, inbox)
        publisher = a.publisher("/uav7/odometry", m.Odometry)
        wait_until(lambda: publisher.subscription_count() >= 1, what="rclpy discovery")
        sent = ros_samples.odometry()
        publisher.publish(sent)
        assert inbox.wait_for() == sent
        assert threading.current_thread().name not in inbox.threads


@pytest.mark.dds
def test_ros_args_remap_the_namespace_node_name_and_topics() -> None:
    args = ["-r", "__ns:=/fleet_a", "-r", "__node:=renamed", "-r", "chatter:=talk"]
    with open_transport("original", ros_args=args) as node, open_transport("listener") as other:
        assert node.name == "/fleet_a/renamed"
        relative = node.publisher("uav1/odometry", m.Odometry)
        assert relative.topic == "/fleet_a/uav1/odometry"
        absolute = node.publisher("/fleet/assignment", m.String)
        assert absolute.topic == "/fleet/assignment"
        remapped = node.publisher("chatter", m.String)
        assert remapped.topic == "/fleet_a/talk"
        inbox: Inbox[m.String] = Inbox()
        other.subscribe("/fleet_a/talk", m.String, inbox)
        wait_until(lambda: remapped.subscription_count() >= 1, what="the remapped topic")
        remapped.publish(m.String("hello"))
        assert inbox.wait_for() == m.String("hello")


HORIZON = Parameter("nmpc.horizon", 20, "prediction horizon [samples]", minimum=5, maximum=200)
SAMPLING = Parameter("nmpc.sampling_time", 0.05, "sampling time [s]", minimum=0.001, maximum=1.0)


@pytest.mark.dds
def test_declared_parameters_take_ros_overrides_and_show_their_descriptors() -> None:
    args = ["-p", "nmpc.horizon:=30"]
    with open_transport("tuned", namespace="fleet_b", ros_args=args) as node:
        values = node.declare_parameters([HORIZON, SAMPLING])
        assert values == {"nmpc.horizon": 30, "nmpc.sampling_time": 0.05}
        # What `ros2 param describe/get` does: the node's own parameter services.
        context = Context()
        rclpy.init(context=context)
        client_node = rclpy.create_node("param_client", context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(client_node)
        try:
            describe = client_node.create_client(
                DescribeParameters, "/fleet_b/tuned/describe_parameters"
            )
            assert describe.wait_for_service(timeout_sec=60)
            future = describe.call_async(DescribeParameters.Request(names=["nmpc.horizon"]))
            executor.spin_until_future_complete(future, timeout_sec=60)
            (descriptor,) = future.result().descriptors  # type: ignore[union-attr]
            assert descriptor.description == "prediction horizon [samples]"
            assert descriptor.read_only
            assert (
                descriptor.integer_range[0].from_value,
                descriptor.integer_range[0].to_value,
            ) == (
                5,
                200,
            )
            get = client_node.create_client(GetParameters, "/fleet_b/tuned/get_parameters")
            assert get.wait_for_service(timeout_sec=60)
            future = get.call_async(GetParameters.Request(names=["nmpc.sampling_time"]))
            executor.spin_until_future_complete(future, timeout_sec=60)
            assert future.result().values[0].double_value == 0.05  # type: ignore[union-attr]
        finally:
            executor.shutdown()
            client_node.destroy_node()
            context.try_shutdown()


@pytest.mark.dds
@pytest.mark.parametrize(
    ("override", "message"),
    [("nmpc.horizon:=2", "nmpc.horizon"), ("nmpc.horizon:=fast", "nmpc.horizon")],
)
def test_a_bad_parameter_override_is_refused_naming_it(override: str, message: str) -> None:
    with (
        open_transport("refusing", ros_args=["-p", override]) as node,
        pytest.raises(ValueError, match=f"ROS parameter {message}"),
    ):
        node.declare_parameters([HORIZON])

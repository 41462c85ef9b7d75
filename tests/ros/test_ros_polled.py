"""Polled subscriptions: messages wait in the middleware until taken, on the taker's thread."""

from __future__ import annotations

import pytest
import ros_samples
from ros_helpers import Inbox, wait_until

from cnmpc_fleet.ros import msgs as m
from cnmpc_fleet.ros import topics
from cnmpc_fleet.ros.transport import Qos, open_transport
from udp_proxy.loopback_transport import LoopbackTransport


def _positions(taken: list[m.Odometry]) -> list[float]:
    return [msg.pose.pose.position.x for msg in taken]


@pytest.mark.dds
def test_a_polled_subscription_on_rclpy_hands_over_the_newest_messages_when_taken() -> None:
    with open_transport("polled_a") as a, open_transport("polled_b") as b:
        polled = b.subscribe_polled("/uav7/odometry", m.Odometry, Qos(depth=3))
        assert polled.topic == "/uav7/odometry"
        heard: Inbox[m.Odometry] = Inbox()
        b.subscribe("/uav7/odometry", m.Odometry, heard)  # the same node's callback one
        publisher = a.publisher("/uav7/odometry", m.Odometry)
        wait_until(lambda: publisher.subscription_count() >= 2, what="rclpy discovery")
        wait_until(lambda: polled.publisher_count() == 1, what="the graph")
        assert polled.take() == []
        for x in (1.0, 2.0, 3.0, 4.0, 5.0):
            publisher.publish(ros_samples.odometry(x=x))
        heard.wait_for(lambda msg: msg.pose.pose.position.x == 5.0)
        taken: list[m.Odometry] = []
        wait_until(lambda: bool(taken.extend(polled.take())) or len(taken) >= 3, what="a take")
        assert _positions(taken) == [3.0, 4.0, 5.0]  # keep-last 3, oldest first
        assert taken[-1] == ros_samples.odometry(x=5.0)
        assert polled.take() == []  # taken once
        publisher.publish(ros_samples.odometry(x=6.0))
        heard.wait_for(lambda msg: msg.pose.pose.position.x == 6.0)
        wait_until(lambda: bool(taken.extend(polled.take())) or len(taken) >= 4, what="a take")
        assert _positions(taken)[3:] == [6.0]
        polled.close()
        polled.close()
        publisher.publish(ros_samples.odometry(x=7.0))
        heard.wait_for(lambda msg: msg.pose.pose.position.x == 7.0)
        assert polled.take() == []


@pytest.mark.dds
def test_a_polled_subscription_refuses_a_second_type_on_its_topic() -> None:
    with open_transport("polled_c") as node:
        node.subscribe_polled("/uav7/odometry", m.Odometry, topics.STREAM_SUBSCRIBER)
        with pytest.raises(TypeError, match="already carries"):
            node.subscribe_polled("/uav7/odometry", m.String)


def test_the_generic_polled_subscription_keeps_the_newest_depth_until_taken() -> None:
    transport = LoopbackTransport()
    polled = transport.subscribe_polled("uav2/odometry", m.Odometry, Qos(depth=2))
    publisher = transport.publisher("/uav2/odometry", m.Odometry)
    assert polled.topic == "/uav2/odometry"
    for x in (1.0, 2.0, 3.0):
        publisher.publish(ros_samples.odometry(x=x))
    assert _positions(polled.take()) == [2.0, 3.0]
    assert polled.take() == []
    polled.close()
    publisher.publish(ros_samples.odometry(x=4.0))
    assert polled.take() == []
    assert publisher.subscription_count() == 0

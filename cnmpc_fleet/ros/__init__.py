"""Give the fleet's ROS 2 nodes one transport on rclpy (ROS 2 Jazzy, Fast DDS).

Node logic imports the message dataclasses (`msgs`, `fleet_msgs`) and this package's
transport API; only `backend_rclpy` imports rclpy.
"""

from cnmpc_fleet.ros.transport import (
    DEFAULT,
    LATCHED,
    SENSOR_DATA,
    Durability,
    Parameter,
    PolledSubscription,
    Publisher,
    Qos,
    Reliability,
    Subscription,
    Transport,
    TransportSettings,
    open_transport,
    split_ros_args,
    use_ros_args,
)

__all__ = [
    "DEFAULT",
    "LATCHED",
    "SENSOR_DATA",
    "Durability",
    "Parameter",
    "PolledSubscription",
    "Publisher",
    "Qos",
    "Reliability",
    "Subscription",
    "Transport",
    "TransportSettings",
    "open_transport",
    "split_ros_args",
    "use_ros_args",
]

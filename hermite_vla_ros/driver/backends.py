"""The driver backends that live on the ROS side, registered in
:mod:`robot_drivers.registry` (which never imports ROS).

``ros2_control`` (:class:`~hermite_vla_ros.driver.ros2_control_bridge.Ros2ControlBridge`)
publishes and subscribes on the hosting rclpy node, so its entry ``needs`` the ``node``;
its module (and rclpy) is imported only when the backend is built. Imported by the package's
``__init__``, so every program that uses hermite_vla_ros sees the backend.
"""
from __future__ import annotations

from robot_drivers.backend_configs import Ros2ControlConfig
from robot_drivers.registry import DriverEntry, known_backends, register

ROS2_CONTROL = DriverEntry("ros2_control", "hermite_vla_ros.driver.ros2_control_bridge:create",
                           Ros2ControlConfig, needs=("node",))

if ROS2_CONTROL.name not in known_backends():  # importable twice (reloads, tests)
    register(ROS2_CONTROL)

"""hermite_vla_ros: ROS 2 deployment stack for chunked VLA policies with Hermite priors.

Pure cores here never import rclpy; only ``nodes/`` (and the ros2_control bridge) do.
"""
from __future__ import annotations

import hermite_vla_ros.driver.backends  # noqa: F401  (registers the ROS-side driver backends)

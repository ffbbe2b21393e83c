"""hermite_vla_ros: ROS 2 deployment stack for chunked VLA policies with Hermite priors.

Pure cores here never import rclpy; only ``nodes/`` (and the ros2_control bridge) do.
"""

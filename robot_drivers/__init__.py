"""robot_drivers: the ``Driver`` interface, its backends, MuJoCo scenes and kinematics.

This package never imports ROS.
"""

"""policy_server: models, the Hermite operator, the Policy interface and websocket serving.

This package never imports ROS: it runs on a GPU box that has no ROS install.
"""

"""policy_node logic (no rclpy): its configuration, observation assembly, the inference worker
and the Policy backend."""

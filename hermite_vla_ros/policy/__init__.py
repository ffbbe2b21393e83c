"""policy_node logic: observation assembly, the inference worker and the Policy backend (no rclpy)."""

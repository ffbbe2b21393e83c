"""driver_node logic: the control tick, the lock-step clock and the ros2_control bridge."""

"""driver_node logic: the stack clock and tick loop (loop.py), the control tick (tick.py), both
pure; and the ros2_control bridge backend (speaks ROS)."""

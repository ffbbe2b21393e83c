"""Live view of the stack in Foxglove (``hermite-vla stack --foxglove [PORT]``): the stack's
ROS messages converted to Foxglove schemas (:mod:`.convert`) and served on a Foxglove
WebSocket server (:mod:`.live`, the ``foxglove-sdk`` package). Pure cores: no rclpy; the ROS
shell is ``hermite_vla_ros/nodes/foxglove_bridge_node.py``."""

"""Recording to rosbag2-compatible MCAP directories (pure core; the node is a thin shell)."""

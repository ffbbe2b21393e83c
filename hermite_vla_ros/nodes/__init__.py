"""ROS 2 node shells (thin: parameters in, messages <-> numpy, calls into a core)."""

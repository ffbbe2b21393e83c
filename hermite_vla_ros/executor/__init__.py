"""Chunk executor core: receding-horizon scheduling, latency alignment, seam blending, limits.

Pure numpy/ruckig; never imports rclpy.
"""

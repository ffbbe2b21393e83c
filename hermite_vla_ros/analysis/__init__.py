"""Seam analysis from bags: metrics, reading, plots, Rerun, counterfactual replay (no rclpy)."""

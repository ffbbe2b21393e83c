"""Teleoperated demonstrations: input devices -> EE-delta chunks (pure core) and the demo
session of ``hermite-vla record-demos`` (``session.py``, a ROS shell)."""

"""Environment for every ROS process the project starts: localhost-only discovery, a private
domain id and a log directory. Pure Python (no rclpy)."""
from __future__ import annotations

import os
import random
from pathlib import Path

LOCALHOST_ENV = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "RMW_IMPLEMENTATION": "rmw_fastrtps_cpp"}


def pick_domain_id(seed: int | None = None) -> int:
    """A domain id in 1..100 (FastDDS localhost ports stay below 65535), derived from the pid
    unless a seed is given, so parallel runs do not see each other."""
    rng = random.Random(os.getpid() if seed is None else seed)
    return rng.randint(1, 100)


def ros_environment(
    domain_id: int | None = None, log_dir: str | Path | None = None, base: dict | None = None
) -> dict[str, str]:
    """Return a copy of ``base`` (default: os.environ) with the project's ROS settings.

    An existing ``ROS_DOMAIN_ID`` in ``base`` is kept unless ``domain_id`` is given.
    """
    env = dict(os.environ if base is None else base)
    env.update(LOCALHOST_ENV)
    if domain_id is not None:
        env["ROS_DOMAIN_ID"] = str(domain_id)
    env.setdefault("ROS_DOMAIN_ID", str(pick_domain_id()))
    if log_dir is not None:
        env["ROS_LOG_DIR"] = str(log_dir)
    env.setdefault("ROS_LOG_DIR", str(Path(os.environ.get("TMPDIR", "/tmp")) / "hermite_vla_ros_logs"))
    env.setdefault("MUJOCO_GL", "egl")
    env.setdefault("PYOPENGL_PLATFORM", "egl")
    return env


def apply_ros_environment(domain_id: int | None = None, log_dir: str | Path | None = None) -> None:
    """Apply :func:`ros_environment` to this process (call before importing rclpy)."""
    os.environ.update(ros_environment(domain_id, log_dir))

"""Test session setup and the fixtures shared by the ROS node tests.

Every ROS process uses localhost-only discovery, a session domain id and a temporary log
directory (``ROS_AUTOMATIC_DISCOVERY_RANGE``, ``ROS_DOMAIN_ID``, ``ROS_LOG_DIR`` set before any
test imports rclpy); MuJoCo renders off-screen with EGL. In-process node tests take
``ros_domain`` / ``ros``: a context of their own on a domain probed free of other nodes.
Helpers that are not fixtures (``wait_for``, ``node_parameters``, ...) are in ros_fixtures.py.
"""
from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from hermite_vla_ros.ros_env import apply_ros_environment, pick_domain_id  # noqa: E402

_LOG_DIR = tempfile.mkdtemp(prefix="hermite_vla_ros_test_logs_")
# prompts embedded by tests (and the nodes they start) go to a throw-away cache, not ~/.cache
os.environ["HERMITE_PROMPT_CACHE"] = tempfile.mkdtemp(prefix="hermite_vla_ros_test_prompts_")
apply_ros_environment(domain_id=int(os.environ.get("HVR_TEST_DOMAIN_ID", pick_domain_id())),
                      log_dir=_LOG_DIR)


@pytest.fixture
def ros_domain():
    """``(context, domain_id)``: an initialised rclpy Context on a domain a discovery probe
    showed empty; shut down after the test (use ``ros`` to also spin nodes)."""
    pytest.importorskip("rclpy")
    import rclpy
    from ros_fixtures import free_domain_context

    ctx, domain = free_domain_context()
    try:
        yield ctx, domain
    finally:
        rclpy.try_shutdown(context=ctx)


@pytest.fixture
def ros(ros_domain):
    """A :class:`ros_fixtures.RosSession` on ``ros_domain``: node factories (``make``,
    ``node``), one executor thread per node (``spin``), torn down in order after the test."""
    from ros_fixtures import RosSession

    session = RosSession(*ros_domain)
    try:
        yield session
    finally:
        session.stop()

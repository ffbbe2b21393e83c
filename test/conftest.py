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
from hypothesis import settings

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from hermite_vla_ros.ros_env import apply_ros_environment, pick_domain_id  # noqa: E402
from property_examples import QUICK_EXAMPLES, QUICK_PROFILE  # noqa: E402
from slow_tests import SLOW, SLOW_FIXTURES  # noqa: E402

settings.register_profile(QUICK_PROFILE, max_examples=QUICK_EXAMPLES)
"""The quick tier's profile (``--hypothesis-profile quick``): property tests with their own
counts cap them through ``property_examples.examples``."""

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


ROS_FIXTURES = frozenset({"ros", "ros_domain"})
"""Fixtures that start rclpy: a test using any of them (directly or through another fixture)
is marked ``ros``."""
ROS_MODULES = ("rclpy", "ros_fixtures", "launch")
"""A test module holding anything imported from these is ROS through and through: all its
tests are marked ``ros``."""


def _module_uses_ros(module) -> bool:
    for value in vars(module).values():
        name = getattr(value, "__module__", None) or getattr(value, "__name__", "")
        if isinstance(name, str) and name.split(".")[0] in ROS_MODULES:
            return True
    return False


def pytest_collection_modifyitems(config, items):
    """Mark ``ros`` every test that starts rclpy through the ROS fixtures or whose module
    imports rclpy / ros_fixtures, and ``slow`` the tests slow_tests.py lists (the quick tier,
    ``-m "not slow and not ros"``, leaves both out); tests that start node processes some
    other way carry ``ros`` themselves."""
    uses_ros: dict[str, bool] = {}
    for item in items:
        module = getattr(item, "module", None)
        if module is not None and module.__name__ not in uses_ros:
            uses_ros[module.__name__] = _module_uses_ros(module)
        fixtures = set(getattr(item, "fixturenames", ()))
        if ROS_FIXTURES & fixtures or (module is not None and uses_ros[module.__name__]):
            item.add_marker(pytest.mark.ros)
        function = getattr(item, "originalname", None) or item.name
        if SLOW_FIXTURES & fixtures or (module is not None and function in SLOW.get(
                module.__name__.rsplit(".", 1)[-1], ())):
            item.add_marker(pytest.mark.slow)

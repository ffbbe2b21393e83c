"""Test session setup: every ROS process uses localhost-only discovery, a private domain id
(one per test run) and a temporary log directory; MuJoCo renders off-screen with EGL."""
from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from hermite_vla_ros.ros_env import apply_ros_environment, pick_domain_id  # noqa: E402

_LOG_DIR = tempfile.mkdtemp(prefix="hermite_vla_ros_test_logs_")
apply_ros_environment(domain_id=int(os.environ.get("HVR_TEST_DOMAIN_ID", pick_domain_id())),
                      log_dir=_LOG_DIR)

# Tests whose pass/fail depends on wall-clock scheduling of several rclpy nodes, simulators or
# servers (DDS discovery, lock-step round trips, franky-sim pacing). On a loaded 2-core CI
# machine they can miss a liveness deadline; they are re-run up to twice (pytest-rerunfailures,
# shown as "R" in the report) so that only a failure that repeats fails the suite.
TIMING_SENSITIVE = {
    "test_driver_node.py", "test_driver_node_process.py", "test_ros2_control_bridge.py",
    "test_policy_node.py", "test_server_client.py", "test_franka_node.py",
    "test_franka_driver.py", "test_chunk_executor_node.py", "test_recorder_node.py",
    "test_stack_e2e.py", "test_ros_wheels.py",
}


def pytest_collection_modifyitems(config, items):
    import pytest

    for item in items:
        if item.path.name in TIMING_SENSITIVE:
            item.add_marker(pytest.mark.flaky(reruns=2, reruns_delay=2))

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

"""driver_node as the stack starts it: a separate process with the platform YAML as its
params file, talking to this test over FastDDS on localhost (a probed-free private domain);
SIGINT shuts it down cleanly."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import Image, JointState  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from vla_contracts import topics as T  # noqa: E402
from hermite_vla_ros.messages import from_stamp  # noqa: E402
from hermite_vla_ros.ros_env import ros_environment  # noqa: E402
from ros_fixtures import call_service, wait_for  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
pytestmark = pytest.mark.timeout(240)


def test_driver_node_process_with_params_file(ros, tmp_path):
    env = ros_environment(domain_id=ros.domain_id, log_dir=tmp_path / "ros", base=dict(os.environ))
    cmd = [sys.executable, "-m", "hermite_vla_ros.nodes.driver_node", "--ros-args",
           "--params-file", str(ROOT / "config" / "franka_sim.yaml"),
           "-p", "use_sim_time:=false", "-p", "driver.real_time_factor:=0.0"]
    proc = subprocess.Popen(cmd, env=env, cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    node = ros.node("driver_node_process_probe")
    got = {"clock": [], "joints": [], "image": []}
    node.create_subscription(Clock, T.CLOCK, lambda m: got["clock"].append(from_stamp(m.clock)), 10)
    node.create_subscription(JointState, T.JOINT_STATES, lambda m: got["joints"].append(m), 10)
    node.create_subscription(Image, T.camera_image("wrist"), lambda m: got["image"].append(m), 10)
    reset = node.create_client(Trigger, T.DRIVER_RESET)
    ros.spin()
    try:
        def published() -> bool:
            assert proc.poll() is None, proc.stdout.read()
            return bool(got["clock"] and got["joints"] and got["image"] and max(got["clock"]) > 0.2)

        # no executor commands: lock-step still advances (after lockstep_wait_s per tick)
        wait_for(published, 120, what="/clock past 0.2 s, /joint_states and a wrist image",
                 detail=lambda: {k: len(v) for k, v in got.items()})
        assert len(got["joints"][-1].name) == 7
        assert (got["image"][-1].width, got["image"][-1].height) == (96, 96)  # from the YAML
        resp = call_service(reset)
        assert resp.success and resp.message
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            out, _ = proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, _ = proc.communicate()
    assert proc.returncode == 0, out

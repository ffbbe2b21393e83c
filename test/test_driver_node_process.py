"""driver_node as the stack starts it: a separate process with the platform YAML as its
params file, talking to this test over FastDDS on localhost; SIGINT shuts it down cleanly."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import Image, JointState  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from vla_contracts import topics as T  # noqa: E402
from hermite_vla_ros.messages import from_stamp  # noqa: E402
from hermite_vla_ros.ros_env import ros_environment  # noqa: E402
from test_driver_node_support import private_context  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
pytestmark = pytest.mark.timeout(90)


def test_driver_node_process_with_params_file(tmp_path):
    ctx, domain = private_context()
    env = ros_environment(domain_id=domain, log_dir=tmp_path / "ros", base=dict(os.environ))
    cmd = [sys.executable, "-m", "hermite_vla_ros.nodes.driver_node", "--ros-args",
           "--params-file", str(ROOT / "config" / "franka_sim.yaml"),
           "-p", "use_sim_time:=false", "-p", "driver.real_time_factor:=0.0"]
    proc = subprocess.Popen(cmd, env=env, cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    node = rclpy.create_node("driver_node_process_probe", context=ctx)
    got = {"clock": [], "joints": [], "image": []}
    node.create_subscription(Clock, T.CLOCK, lambda m: got["clock"].append(from_stamp(m.clock)), 10)
    node.create_subscription(JointState, T.JOINT_STATES, lambda m: got["joints"].append(m), 10)
    node.create_subscription(Image, T.camera_image("wrist"), lambda m: got["image"].append(m), 10)
    reset = node.create_client(Trigger, T.DRIVER_RESET)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    th = threading.Thread(target=ex.spin, daemon=True)
    th.start()
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not (
                got["clock"] and got["joints"] and got["image"] and max(got["clock"]) > 0.2):
            assert proc.poll() is None, proc.stdout.read()
            time.sleep(0.05)
        assert got["clock"] and got["joints"] and got["image"], "driver_node published nothing"
        # no executor commands: lock-step still advances (after lockstep_wait_s per tick)
        assert max(got["clock"]) > 0.2
        assert len(got["joints"][-1].name) == 7
        assert (got["image"][-1].width, got["image"][-1].height) == (96, 96)  # from the YAML
        assert reset.wait_for_service(timeout_sec=10)
        fut = reset.call_async(Trigger.Request())
        deadline = time.monotonic() + 10
        while not fut.done() and time.monotonic() < deadline:
            time.sleep(0.02)
        assert fut.result().success and fut.result().message
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            out, _ = proc.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, _ = proc.communicate()
        ex.shutdown()
        th.join(timeout=5)  # the spin thread ends before the context does
        node.destroy_node()
        rclpy.shutdown(context=ctx)
    assert proc.returncode == 0, out

"""driver_node with the Franka backend against franky-sim in its own process (libfranka's
protocol on loopback):
commands in, pose out, a planner rejection on /diagnostics, /driver/recover resumes motion."""
from __future__ import annotations

import dataclasses
import os
import random
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
franky_sim = pytest.importorskip("franky_sim")
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from geometry_msgs.msg import PoseStamped  # noqa: E402
from rclpy.executors import MultiThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from vla_contracts import topics as T  # noqa: E402
from hermite_vla_ros.config import flat_parameters, load_config  # noqa: E402
from hermite_vla_ros.messages import msg_to_pose, pose_to_msg  # noqa: E402
from hermite_vla_ros.nodes.driver_node import DriverNode  # noqa: E402
from robot_drivers.base import Pose  # noqa: E402
from test_driver_node_support import private_context  # noqa: E402

pytestmark = pytest.mark.timeout(120)


def _start_sim():
    """franky-sim (MuJoCo FR3) in its own process, as a real robot would be: libfranka's
    protocol on a private 127.x address. Returns (process, hostname)."""
    rng = random.Random(os.getpid() + 1)
    for _ in range(3):
        host = f"127.0.{rng.randint(1, 250)}.{rng.randint(2, 250)}"
        proc = subprocess.Popen([sys.executable, "-m", "franky_sim.run_server", "-s", "mujoco",
                                 "--hostname", host], stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True)
        for line in proc.stdout:
            if "Connect to the server using" in line:
                # keep draining its output so a full pipe can never stall the simulator
                threading.Thread(target=proc.stdout.read, daemon=True).start()
                return proc, host
        proc.wait()
    raise RuntimeError("franky-sim did not start on any of 3 loopback addresses")


@pytest.fixture
def franka_stack():
    sim_proc, host = _start_sim()
    cfg = load_config("franka_sim")
    fr = dataclasses.replace(cfg.driver.franka, host=host, relative_dynamics_factor=0.4)
    # a box so large that only franky's own planner can reject the absurd target below
    drv = dataclasses.replace(cfg.driver, backend="franka", franka=fr, command_timeout_s=0.5,
                              workspace_min=(-1e7,) * 3, workspace_max=(1e7,) * 3)
    cfg = dataclasses.replace(cfg, driver=drv)
    ctx, _ = private_context()
    params = [Parameter(k, value=list(v) if isinstance(v, tuple) else v)
              for k, v in flat_parameters(cfg).items()]
    node = DriverNode(context=ctx, parameter_overrides=params)
    client = rclpy.create_node("franka_node_test_client", context=ctx)
    seen = {"pose": [], "diag": []}
    client.create_subscription(PoseStamped, T.ee_pose("arm"), lambda m: seen["pose"].append(m), 10)
    client.create_subscription(DiagnosticArray, T.DIAGNOSTICS, lambda m: seen["diag"].append(m), 10)
    pub = client.create_publisher(PoseStamped, T.ee_command("arm"), 10)
    target = {"pose": None}
    client.create_timer(1 / 30, lambda: target["pose"] is not None and pub.publish(
        pose_to_msg(target["pose"], client.get_clock().now().nanoseconds * 1e-9, "base")))
    ex = MultiThreadedExecutor(num_threads=2, context=ctx)
    ex.add_node(node)
    ex.add_node(client)
    th = threading.Thread(target=ex.spin, daemon=True)
    th.start()
    try:
        yield node, client, seen, target
    finally:
        node.close()
        ex.shutdown()
        th.join(timeout=5)  # the spin thread ends before the context does
        client.destroy_node()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
        sim_proc.send_signal(signal.SIGINT)
        try:
            sim_proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            sim_proc.kill()
            sim_proc.wait()


def _wait(pred, timeout=15.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.02)
    return False


def _pos(seen):
    return msg_to_pose(seen["pose"][-1])[0].position


def test_franka_through_driver_node(franka_stack):
    node, client, seen, target = franka_stack
    assert _wait(lambda: len(seen["pose"]) > 0)
    p0 = msg_to_pose(seen["pose"][-1])[0]
    goal = Pose(p0.position + np.array([0.0, 0.04, -0.03]), p0.quat_xyzw)
    target["pose"] = goal
    ok = _wait(lambda: np.linalg.norm(_pos(seen) - goal.position) < 0.002)
    assert ok, f"EE error {(_pos(seen) - goal.position).tolist()} m, fault {node.driver.fault}"
    target["pose"] = Pose(np.array([1.0e5, 0.0, 0.5]), p0.quat_xyzw)
    ok = _wait(lambda: seen["diag"] and seen["diag"][-1].status[0].level == DiagnosticStatus.ERROR,
               30.0)
    status = seen["diag"][-1].status[0]
    assert ok, (node.driver.fault, status.message, _pos(seen).tolist())
    assert "franka_motion" in status.message and "Motion planner failed" in status.message, \
        status.message
    back = Pose(p0.position, p0.quat_xyzw)
    target["pose"] = back
    cli = client.create_client(Trigger, T.DRIVER_RECOVER)
    assert cli.wait_for_service(timeout_sec=5)
    fut = cli.call_async(Trigger.Request())
    assert _wait(fut.done, 10) and fut.result().success, fut.result()
    assert _wait(lambda: np.linalg.norm(_pos(seen) - back.position) < 0.002)
    assert _wait(lambda: seen["diag"][-1].status[0].level == DiagnosticStatus.OK, 5)

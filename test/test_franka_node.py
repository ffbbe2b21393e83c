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

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
franky_sim = pytest.importorskip("franky_sim")
from diagnostic_msgs.msg import DiagnosticStatus  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from vla_contracts import topics as T  # noqa: E402
from hermite_vla_ros.config import load_config  # noqa: E402
from hermite_vla_ros.nodes.driver_node import DriverNode  # noqa: E402
from robot_drivers.base import Pose  # noqa: E402
from ros_fixtures import TargetStreamer, call_service, driver_received_after, wait_for  # noqa: E402

pytestmark = pytest.mark.timeout(300)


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
def franka_sim():
    """franky-sim's process and host; SIGINT after the test (after the node let go of it)."""
    sim_proc, host = _start_sim()
    try:
        yield host
    finally:
        sim_proc.send_signal(signal.SIGINT)
        try:
            sim_proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            sim_proc.kill()
            sim_proc.wait()


@pytest.fixture
def franka_stack(franka_sim, ros):
    cfg = load_config("franka_sim")
    fr = dataclasses.replace(cfg.driver.franka, host=franka_sim, relative_dynamics_factor=0.4)
    # a box so large that only franky's own planner can reject the absurd target below
    drv = dataclasses.replace(cfg.driver, backend="franka", franka=fr, command_timeout_s=0.5,
                              workspace_min=(-1e7,) * 3, workspace_max=(1e7,) * 3)
    node = ros.make(DriverNode, dataclasses.replace(cfg, driver=drv), before_stop="close")
    client = TargetStreamer(ros, "franka_node_test_client")
    ros.spin()
    return node, client


def test_franka_through_driver_node(franka_stack):
    node, c = franka_stack
    wait_for(lambda: c.poses, what="the first /arm/ee_pose")
    p0 = c.pose()
    goal = Pose(p0.position + np.array([0.0, 0.04, -0.03]), p0.quat_xyzw)
    c.target = goal
    wait_for(lambda: np.linalg.norm(c.pose().position - goal.position) < 0.002,
             what="the EE within 2 mm of the goal",
             detail=lambda: f"error {(c.pose().position - goal.position).tolist()} m, fault {node.driver.fault}")
    c.target = Pose(np.array([1.0e5, 0.0, 0.5]), p0.quat_xyzw)
    wait_for(lambda: c.level() == DiagnosticStatus.ERROR, what="an ERROR diagnostic",
             detail=lambda: (node.driver.fault, c.pose().position.tolist()))
    assert "franka_motion" in c.message() and "Motion planner failed" in c.message(), c.message()
    back = Pose(p0.position, p0.quat_xyzw)
    driver_received_after(node, c.aim(back), "driver_node to receive the way back")
    resp = call_service(c.node.create_client(Trigger, T.DRIVER_RECOVER))
    assert resp.success, resp
    wait_for(lambda: np.linalg.norm(c.pose().position - back.position) < 0.002,
             what="the EE back within 2 mm of the start after recovery",
             detail=lambda: (c.pose().position.tolist(), node.driver.fault, c.message()))
    wait_for(lambda: c.level() == DiagnosticStatus.OK, what="an OK diagnostic after recovery")

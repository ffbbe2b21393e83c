"""Franka backend on franky-control against franky-sim over loopback (the real libfranka
protocol: the code path a real robot sees). One simulator for the module; each test leaves the
driver recovered."""
from __future__ import annotations

import os
import random
import time

import numpy as np
import pytest

franky = pytest.importorskip("franky")
franky_sim = pytest.importorskip("franky_sim")
from franky_sim.mujoco_simulator import MujocoSimulator  # noqa: E402

from robot_drivers.backend_configs import FrankaConfig  # noqa: E402
from robot_drivers.base import DriverError, Pose  # noqa: E402
from vla_contracts.poses import EETarget
from robot_drivers.config import DriverConfig  # noqa: E402
from robot_drivers.registry import create_driver  # noqa: E402

pytestmark = pytest.mark.timeout(300)

DT = 1.0 / 30.0
REACH_S = 30.0  # liveness only: franky-sim runs slower than real time on a loaded 2-core CI
SIM: dict = {}  # the module's franky-sim simulator (its clock tells how fast it really ran)


@pytest.fixture(scope="module")
def sim_host():
    """franky-sim (MuJoCo FR3) serving libfranka's protocol on a private 127.x address."""
    rng = random.Random(os.getpid())
    candidates = [f"127.0.{rng.randint(1, 250)}.{rng.randint(2, 250)}" for _ in range(20)]
    sim = MujocoSimulator()
    sim.init()
    robot = sim.add_robot()
    server = franky_sim.SimulationServer(sim, hostname_candidates=candidates)
    server.init()
    server.run_async()
    SIM["sim"] = sim
    try:
        yield robot.hostname
    finally:
        server.cleanup()
        sim.cleanup()


def _driver(host: str, box: float | None = None):
    """A connected driver; ``box`` (m) replaces the workspace box by +-box on every axis."""
    cfg = FrankaConfig(host=host, relative_dynamics_factor=0.4)
    extra = {} if box is None else {"workspace_min": (-box,) * 3, "workspace_max": (box,) * 3}
    drv = create_driver(DriverConfig(backend="franka", franka=cfg, **extra), ("arm",))
    drv.connect()
    return drv


def _track(drv, pos, quat, gripper=0.0, seconds=REACH_S, tol=0.002):
    """Command the same target each tick until reached (or ``seconds`` pass); return error (m)."""
    err = np.inf
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        drv.command({"arm": EETarget(Pose(np.asarray(pos), np.asarray(quat)), gripper)})
        time.sleep(DT)
        err = float(np.linalg.norm(drv.read_state().arms["arm"].ee_pose.position - pos))
        if err < tol:
            break
    return err


def _quat_angle(q1, q2):
    return 2.0 * np.arccos(min(1.0, abs(float(np.dot(q1, q2)))))


@pytest.fixture(scope="module")
def driver(sim_host):
    drv = _driver(sim_host)
    try:
        yield drv
    finally:
        drv.close()


def test_cartesian_path_reaches_pose(driver):
    s0 = driver.read_state().arms["arm"]
    assert s0.joint_positions.shape == (7,) and s0.joint_names[0] == "fr3_joint1"
    p0, q0 = s0.ee_pose.position.copy(), s0.ee_pose.quat_xyzw.copy()
    goal = p0 + np.array([0.03, 0.05, -0.04])
    # a short straight Cartesian path streamed at 30 Hz, then held at the goal
    for s in np.linspace(0.0, 1.0, 30)[1:]:
        driver.command({"arm": EETarget(Pose(p0 + s * (goal - p0), q0), 0.0)})
        time.sleep(DT)
    err = _track(driver, goal, q0)
    st = driver.read_state().arms["arm"]
    assert driver.fault is None
    assert err < 0.002, f"reached {st.ee_pose.position}, goal {goal}, error {err * 1e3:.2f} mm"
    assert _quat_angle(st.ee_pose.quat_xyzw, q0) < 0.01
    assert np.linalg.norm(st.joint_positions - s0.joint_positions) > 0.01


def test_gripper_closes_and_opens(driver):
    st = driver.read_state().arms["arm"]
    pos, quat = st.ee_pose.position, st.ee_pose.quat_xyzw
    closed = opened = None
    for target in (1.0, 0.0):
        deadline = time.monotonic() + REACH_S  # until reached
        while time.monotonic() < deadline:
            driver.command({"arm": EETarget(Pose(pos, quat), target)})
            time.sleep(DT)
            g = driver.read_state().arms["arm"].gripper
            if abs(g - target) < 0.1:
                break
        if target == 1.0:
            closed = g
        else:
            opened = g
    assert closed > 0.9 and opened < 0.1, (closed, opened)


def test_workspace_violation_faults_then_recovery_resumes(driver):
    st = driver.read_state().arms["arm"]
    p0, q0 = st.ee_pose.position.copy(), st.ee_pose.quat_xyzw.copy()
    outside = np.array([p0[0], p0[1], 1.5])  # z above the default box's 1.0 m
    driver.command({"arm": EETarget(Pose(outside, q0), 0.0)})
    assert driver.fault is not None and driver.fault.code == "workspace"
    assert "z=1.5000" in driver.fault.reason and "outside" in driver.fault.reason
    # while faulted, commands are ignored: the arm holds
    inside = p0 + np.array([0.0, -0.04, 0.0])
    for _ in range(15):
        driver.command({"arm": EETarget(Pose(inside, q0), 0.0)})
        time.sleep(DT)
    held = driver.read_state().arms["arm"].ee_pose.position
    assert np.linalg.norm(held - p0) < 0.003
    driver.recover()
    assert driver.fault is None
    err = _track(driver, inside, q0)
    assert err < 0.002 and driver.fault is None


def test_planner_rejection_becomes_fault_and_recovery_resumes(sim_host, driver):
    driver.close()  # one libfranka client at a time; reconnect with the box disabled
    free = _driver(sim_host, box=1.0e7)
    try:
        st = free.read_state().arms["arm"]
        p0, q0 = st.ee_pose.position.copy(), st.ee_pose.quat_xyzw.copy()
        absurd = np.array([1.0e5, 0.0, 0.5])  # Ruckig: trajectory duration out of range
        deadline = time.monotonic() + REACH_S  # until the planner refuses
        while free.fault is None and time.monotonic() < deadline:
            free.command({"arm": EETarget(Pose(absurd, q0), 0.0)})
            time.sleep(DT)
        assert free.fault is not None, "franky accepted a 100 km motion"
        assert free.fault.code == "franka_motion"
        assert "Motion planner failed" in free.fault.reason
        assert np.linalg.norm(free.read_state().arms["arm"].ee_pose.position - p0) < 0.003
        free.recover()
        goal = p0 + np.array([0.0, 0.03, 0.0])
        assert _track(free, goal, q0) < 0.002 and free.fault is None
    finally:
        free.close()
        driver.connect()


def test_unreachable_host_is_a_clear_error():
    drv = create_driver(DriverConfig(backend="franka", franka=FrankaConfig(host="127.0.0.254")),
                        ("arm",))
    with pytest.raises(DriverError, match="127.0.0.254"):
        drv.connect()


def test_two_arms_rejected():
    with pytest.raises(DriverError, match="exactly one arm"):
        create_driver(DriverConfig(backend="franka"), ("left", "right"))


def test_streams_a_circle(sim_host, driver):
    """A 3 cm circle streamed at 30 Hz (what the executor sends) is tracked to well under a
    millimetre (0.07 mm RMS measured). franky-sim steps its 1 kHz loop in Python and runs slower than real time on a loaded
    machine, so the stream is paced by the simulator's clock (the robot's time) and the
    driver is given that clock, as a robot's own time base would be."""
    sim = SIM["sim"]
    driver.recover()
    driver.clock = lambda: float(sim.data.time)
    try:
        st = driver.read_state().arms["arm"]
        c, q0 = st.ee_pose.position.copy(), st.ee_pose.quat_xyzw.copy()
        radius, omega = 0.03, 2 * np.pi / 3.0
        errs = []
        t0 = driver.clock()
        for k in range(1, 121):
            t = k * DT
            tgt = c + radius * np.array([0.0, np.sin(omega * t), 1 - np.cos(omega * t)])
            driver.command({"arm": EETarget(Pose(tgt, q0), 0.0)})
            while driver.clock() < t0 + t:  # one control period of robot time
                time.sleep(0.001)
            if k > 30:  # after the start-up transient
                errs.append(np.linalg.norm(driver.read_state().arms["arm"].ee_pose.position - tgt))
    finally:
        driver.clock = time.monotonic
    rms = float(np.sqrt(np.mean(np.square(errs))))
    assert driver.fault is None
    assert rms < 0.001, f"circle tracking RMS {rms * 1e3:.2f} mm"

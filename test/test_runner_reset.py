"""Episode resets without a command step, through the stack's own :class:`StackRunner`.

Real nodes in-process over FastDDS (localhost).

- Simulator: the MuJoCo driver node (bimanual stand-in, lock-step), the chunk executor node, a
  small policy stand-in answering every ``/executor/chunk_request`` with a chunk that moves
  both arms, and the runner running two short episodes. Between them the driver teleports both
  arms back to their start pose; the first command of the new episode must be the new measured
  pose (for both arms), never the pose the previous episode ended at nor a stale one.
- Real hardware (no sim time): a stand-in arm that tracks its command perfectly on ROS time;
  the runner's reset moves the command from a displaced pose to the executor's home pose within
  ``executor.max_velocity`` / ``stop_max_acceleration``, waits for ``holding`` and re-anchors
  with no step; before any pose ``move_home`` fails naming why.
"""
from __future__ import annotations

import dataclasses
import math
import threading
import time

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
from geometry_msgs.msg import PoseStamped  # noqa: E402
from std_msgs.msg import Float64, Header  # noqa: E402
from trajectory_msgs.msg import JointTrajectory  # noqa: E402

from vla_contracts import topics as T  # noqa: E402
from hermite_vla_ros.config import load_config  # noqa: E402
from hermite_vla_ros.messages import chunk_to_msg, from_stamp, msg_to_pose, pose_to_msg  # noqa: E402
from hermite_vla_ros.nodes.chunk_executor_node import ChunkExecutorNode  # noqa: E402
from hermite_vla_ros.nodes.driver_node import DriverNode  # noqa: E402
from hermite_vla_ros.stack.runner import StackError, StackRunner  # noqa: E402
from ros_fixtures import wait_for  # noqa: E402
from vla_contracts.poses import Pose  # noqa: E402
from vla_contracts.rotations import rel_rotvec  # noqa: E402

pytestmark = pytest.mark.timeout(240)
JUMP_M = 0.01  # a measured-pose change this large in one tick is the teleport
EPISODES = 4
EPISODE_S = 2.4  # sim s: at 1 mm per tick the arm moves well past JUMP_M even when chunks lag


def _cfg():
    cfg = load_config("bimanual_sim")
    mj = dataclasses.replace(cfg.driver.mujoco, cameras=("scene",), camera_width=32,
                             camera_height=24, camera_hz=2.0)
    drv = dataclasses.replace(cfg.driver, mujoco=mj, real_time_factor=0.0, lockstep_wait_s=0.05)
    ex = dataclasses.replace(cfg.executor, autostart=False, diagnostics_period_s=0.1)
    return dataclasses.replace(cfg, driver=drv, executor=ex)


class Recorder:
    """Plays the policy (a chunk moving left +x, right -y, 1 mm per step, stamped with the
    request's stamp) and records every command and measured pose per arm."""

    def __init__(self, ros, cfg) -> None:
        self.spec = cfg.chunk
        self.node = ros.node("reset_test_recorder")
        self.lock = threading.Lock()
        self.cmds = {a: [] for a in self.spec.arms}
        self.poses = {a: [] for a in self.spec.arms}
        self.pub = self.node.create_publisher(JointTrajectory, T.ACTION_CHUNK, 10)
        self.node.create_subscription(Header, T.CHUNK_REQUEST, self._on_request, 10)
        for a in self.spec.arms:
            self.node.create_subscription(PoseStamped, T.ee_command(a), self._add(self.cmds[a]), 100)
            self.node.create_subscription(PoseStamped, T.ee_pose(a), self._add(self.poses[a]), 100)

    def _add(self, out: list):
        def cb(msg):
            pose, stamp = msg_to_pose(msg)
            with self.lock:
                out.append((stamp, pose.position.copy(), pose.quat_xyzw.copy()))
        return cb

    def _on_request(self, msg: Header) -> None:
        c = np.zeros((self.spec.T, self.spec.D))
        c[:, 0] = 0.001  # left x
        c[:, 8] = -0.001  # right y
        self.pub.publish(chunk_to_msg(c, from_stamp(msg.stamp), self.spec))

    def sorted(self, which: str, arm: str) -> list:
        with self.lock:
            return sorted(getattr(self, which)[arm], key=lambda x: x[0])


def _angle(q1: np.ndarray, q2: np.ndarray) -> float:
    return 2.0 * math.acos(min(1.0, abs(float(np.dot(q1, q2)))))


def test_first_command_after_a_simulated_reset_is_the_new_measured_pose(ros):
    cfg = _cfg()
    ros.make(DriverNode, cfg, before_stop="close")
    ros.make(ChunkExecutorNode, cfg, params={"use_sim_time": True})
    rec = Recorder(ros, cfg)
    ros.spin()
    runner = StackRunner(cfg, use_sim_time=True, context=ros.context)
    try:
        nodes = ["driver_node", "chunk_executor_node"]
        wait_for(lambda: not runner.readiness(nodes, recorder=False), what="the stack ready",
                 detail=lambda: runner.readiness(nodes, recorder=False))
        wait_for(lambda: rec.node.count_subscribers(T.ACTION_CHUNK), what="chunk discovery")
        # each reset races the driver's teleport against the executor: several of them
        episodes = [runner.run_episode(i, EPISODE_S, False, lambda: False) for i in range(EPISODES)]
    finally:
        runner.close()
    assert all(e.chunks >= 2 for e in episodes), [e.as_dict() for e in episodes]

    for arm in cfg.chunk.arms:
        poses = rec.sorted("poses", arm)
        cmds = rec.sorted("cmds", arm)
        t = np.array([p[0] for p in poses])
        steps = np.linalg.norm(np.diff(np.array([p[1] for p in poses]), axis=0), axis=1)
        for old, new in zip(episodes, episodes[1:]):
            jumps = np.flatnonzero((steps > JUMP_M) & (t[1:] > old.end_s) & (t[1:] <= new.end_s))
            assert len(jumps) >= 1, f"{arm}: no teleport seen before episode {new.index}"
            k = jumps[0] + 1  # first measured pose of the new episode
            t_new = t[k]
            moved = np.linalg.norm(poses[k][1] - poses[k - 1][1])
            assert moved > 1.5 * JUMP_M, f"{arm}: the arm hardly moved ({moved:.4f} m) in {old.index}"
            new_cmds = [c for c in cmds if c[0] >= t_new]
            assert new_cmds and new_cmds[0][0] <= new.end_s, f"{arm}: no command in {new.index}"
            stamp, p, q = new_cmds[0]
            # the pose it re-anchored on: a measured pose of the new episode, not newer than it
            fresh = [m for m in poses[k:] if m[0] <= stamp]
            dist = [max(np.abs(p - m[1]).max(), _angle(q, m[2])) for m in fresh]
            assert fresh and min(dist) < 1e-9, (
                f"{arm}: first command of episode {new.index} at {stamp:.3f} s is {p} - not a "
                f"measured pose of the new episode (nearest {min(dist) if dist else None}; it "
                f"starts at {t_new:.3f} s at {poses[k][1]}, the old one ended at "
                f"{poses[k - 1][1]})")


HOME = Pose(np.array([0.45, 0.0, 0.35]), np.array([1.0, 0.0, 0.0, 0.0]))
AWAY = Pose(np.array([0.6, -0.1, 0.4]), np.array([0.0, 0.0, 0.0, 1.0]))  # 0.17 m, pi rad off


class TrackingArm:
    """A real arm's stand-in on ROS (wall) time: at 30 Hz it publishes as measured pose the
    last command it received (or where it was put), and gripper state 0; records commands."""

    def __init__(self, ros, arm: str = "arm") -> None:
        self.node = ros.node("tracking_arm")
        self.lock = threading.Lock()
        self.pose = HOME
        self.held_until_ns: float = -1.0  # commands stamped <= this are not followed (put())
        self.cmds: list[tuple[float, np.ndarray, np.ndarray]] = []
        self._pose_pub = self.node.create_publisher(PoseStamped, T.ee_pose(arm), 10)
        self._grip_pub = self.node.create_publisher(Float64, T.gripper_state(arm), 10)
        self.node.create_subscription(PoseStamped, T.ee_command(arm), self._on_cmd, 100)
        self.node.create_timer(1.0 / 30.0, self._tick)

    def _on_cmd(self, msg) -> None:
        pose, _ = msg_to_pose(msg)
        ns = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec  # (float s: 0.2 us steps)
        with self.lock:
            self.cmds.append((ns, pose.position.copy(), pose.quat_xyzw.copy()))
            if ns > self.held_until_ns:  # a hand holding the arm overrides older commands
                self.pose = pose

    def _tick(self) -> None:
        with self.lock:
            pose = self.pose
        now = self.node.get_clock().now().nanoseconds * 1e-9
        self._pose_pub.publish(pose_to_msg(pose, now, "base"))
        self._grip_pub.publish(Float64(data=0.0))

    def put(self, pose: Pose) -> float:
        """Move the arm by hand to ``pose`` and hold it there (commands still in flight or
        sent before :meth:`release` are not followed); returns the ROS time (s) of the move."""
        with self.lock:
            self.pose = pose
            self.held_until_ns = math.inf
        return self.node.get_clock().now().nanoseconds * 1e-9

    def release(self) -> None:
        """Let go: from now on the arm follows commands stamped after this moment."""
        with self.lock:
            self.held_until_ns = self.node.get_clock().now().nanoseconds

    def last_cmd(self):
        with self.lock:
            return self.cmds[-1] if self.cmds else None


def _real_cfg():
    cfg = load_config("franka_sim")
    ex = dataclasses.replace(cfg.executor, autostart=False, diagnostics_period_s=0.05,
                             max_velocity=(0.3, 0.3, 0.3, 1.5, 1.5, 1.5))
    return dataclasses.replace(cfg, executor=ex)


def _at(cmd, pose: Pose) -> bool:
    return cmd is not None and np.abs(cmd[1] - pose.position).max() < 1e-12 and \
        _angle(cmd[2], pose.quat_xyzw) < 1e-9


def test_real_arm_reset_moves_home_within_the_stop_limits(ros):
    cfg = _real_cfg()
    node = ros.make(ChunkExecutorNode, cfg, params={"use_sim_time": False})
    arm = TrackingArm(ros)
    ros.spin()
    runner = StackRunner(cfg, use_sim_time=False, context=ros.context)
    try:
        wait_for(lambda: not runner.readiness(["chunk_executor_node"], recorder=False),
                 what="the stack ready", detail=lambda: runner.readiness(["chunk_executor_node"], False))
        wait_for(lambda: _at(arm.last_cmd(), HOME), what="the executor holding its home pose")
        arm.put(AWAY)  # moved by hand; the executor re-anchors there (the home stays)
        runner.call(T.EXECUTOR_RESET)
        arm.release()  # the executor re-anchors on the held pose: its commands are AWAY now
        wait_for(lambda: _at(arm.last_cmd(), AWAY), what="the executor holding the displaced pose",
                 detail=arm.last_cmd)
        n = len(arm.cmds)
        wait_for(lambda: len(arm.cmds) > n + 2, what="commands holding the displaced pose")
        t0 = arm.cmds[n - 1][0]  # at rest on AWAY from here until the runner's reset
        started = time.monotonic()
        assert runner.reset_scene() == ""
        took = time.monotonic() - started
        # the reset re-anchors on the next measured pose: "idle" until then, then "holding"
        wait_for(lambda: runner.executor_state is not None and runner.executor_state[1] == "holding",
                 timeout=10.0, what="the executor holding after its re-anchor",
                 detail=lambda: runner.executor_state)
        n_after_reset = len(arm.cmds)
        wait_for(lambda: len(arm.cmds) > n_after_reset + 10, what="commands after the reset")
    finally:
        runner.close()
    with arm.lock:
        cmds = [c for c in arm.cmds if c[0] >= t0]
    t = np.array([(c[0] - t0) * 1e-9 for c in cmds])
    p = np.array([c[1] for c in cmds])
    q = np.array([c[2] for c in cmds])
    assert np.all(np.diff(t) > 0)
    # divided differences: on wall-clock ticks with jitter, (v_k - v_(k-1)) / h_k of a motion
    # within the limits can exceed them; 2 (v_k - v_(k-1)) / (t_k - t_(k-2)) cannot
    h = np.diff(t)[:, None]
    v = np.concatenate([np.diff(p, axis=0) / h, rel_rotvec(q[1:], q[:-1]) / h], axis=1)
    a = 2.0 * np.diff(v, axis=0) / (t[2:] - t[:-2])[:, None]
    # tolerance: the executor's clock is float seconds since the epoch (0.24 us resolution),
    # 7e-6 of a 33 ms tick; its velocities carry that relative error, accelerations ~1e-4
    ex = cfg.executor
    # the guaranteed limits (the final limiter); the stop limits are what the move is planned
    # with, and its settling at home brakes within the guaranteed ones (docs/safety.md)
    for name, x, lim, tol in (("velocity", v, ex.max_velocity, 2e-5),
                              ("acceleration", a, ex.max_acceleration, 2e-3)):
        over = np.abs(x) / (np.asarray(lim) * (1 + tol) + 1e-9)
        k, ax = np.unravel_index(np.argmax(over), over.shape)
        assert over.max() <= 1.0, (f"{name} of axis {ax} at t={t[k + 1]:.4f} s: {x[k, ax]:.6g}, "
                                   f"limit {lim[ax]:g}")
    assert (np.abs(v) / np.asarray(ex.max_velocity)).max() > 0.9  # it cruised: not vacuous
    assert took > 1.0, f"the runner did not wait for the move ({took:.2f} s)"
    # it ended at home and stayed there across the executor's re-anchor (no step)
    assert _at(cmds[-1], HOME)
    assert node.core.state == "holding" and node.home is not None


def test_real_arm_move_home_before_any_pose_fails_naming_why(ros):
    cfg = _real_cfg()
    ros.make(ChunkExecutorNode, cfg, params={"use_sim_time": False})
    ros.spin()
    runner = StackRunner(cfg, use_sim_time=False, context=ros.context)
    try:
        wait_for(lambda: runner._triggers[T.EXECUTOR_HOME].service_is_ready(),
                 what="the home service")
        with pytest.raises(StackError, match="no home pose yet"):
            runner.move_home()
    finally:
        runner.close()

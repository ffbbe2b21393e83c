"""chunk_executor_node ``/executor/home``, ``/executor/reset`` and ``/executor/suspend``
in-process over FastDDS (localhost), sim time stepped in lock-step by the harness of
test_chunk_executor_node (it plays driver and policy).

- home = the first measured poses after start-up: after a re-anchor on a displaced pose,
  ``/executor/home`` brings the command back to home on a trajectory whose finite-difference
  velocity / acceleration stay within ``executor.max_velocity`` / ``stop_max_acceleration``
  (test/motion_checks.py), reports ``moving`` and then ``holding`` on ``/diagnostics``, and
  ends exactly at home at the planned duration its reply names;
- home before any pose, or while waiting for poses after a reset, fails naming why;
- reset re-anchors only on poses stamped after it, for every arm (a pre-reset pose stamped at
  the reset time, or another arm's older pose, is never used): the first command after it is
  the new measured pose; suspend commands nothing until the next reset.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

from vla_contracts import topics as T
from hermite_vla_ros.messages import msg_to_pose, pose_to_msg, to_stamp
from hermite_vla_ros.nodes.chunk_executor_node import ChunkExecutorNode
from hermite_vla_ros.stack.episode import parse_home_reply
from vla_contracts.chunk_spec import ChunkSpec
from vla_contracts.poses import Pose
from vla_contracts.rotations import rel_rotvec
from motion_checks import Limits, check_commands
from rosgraph_msgs.msg import Clock
from std_srvs.srv import Trigger
from ros_fixtures import wait_for
from test_chunk_executor_node import HOME, RATE, Harness, _diag, _run, _wait_discovery

VMAX = (0.2, 0.2, 0.2, 0.5, 0.5, 0.5)  # small enough that the move cruises at the limit
YAW = 0.6  # rad: the displaced pose is HOME rotated about z and shifted
AWAY = Pose(HOME.position + np.array([0.2, -0.1, 0.05]),
            (Rotation.from_euler("z", YAW) * Rotation.from_quat(HOME.quat_xyzw)).as_quat())


class PoseHarness(Harness):
    """The harness, with a settable measured pose per arm (None: that arm publishes none) and
    the commanded quaternions kept."""

    def __init__(self, spec: ChunkSpec, context) -> None:
        self.measured: dict[str, Pose | None] = {a: HOME for a in spec.arms}
        super().__init__(spec, context)
        for name in (T.EXECUTOR_HOME, T.EXECUTOR_SUSPEND):
            self.clients_[name] = self.create_client(Trigger, name)

    def _cmd_cb(self, arm):
        def cb(msg):
            pose, stamp = msg_to_pose(msg)
            with self.lock:
                self.cmds[arm].append((stamp, pose.position.copy(), msg.header.frame_id,
                                       pose.quat_xyzw.copy()))
        return cb

    def step(self) -> None:
        self.sim += 1.0 / RATE
        self.clock_pub.publish(Clock(clock=to_stamp(self.sim)))
        if self.publish_pose:
            for a, pose in self.measured.items():
                if pose is not None:
                    self.pose_pub[a].publish(pose_to_msg(pose, self.sim, "base"))


def _angle(q1: np.ndarray, q2: np.ndarray) -> float:
    """Rotation angle (rad) between two unit quaternions (sign-insensitive)."""
    return 2.0 * math.acos(min(1.0, abs(float(np.dot(q1, q2)))))


def _make(ros, arms: tuple[str, ...] = ("arm",), **executor):
    spec = ChunkSpec(T=10, W=5, rate_hz=RATE, arms=arms)
    params = {"use_sim_time": True, "chunk.T": spec.T, "chunk.W": spec.W,
              "chunk.rate_hz": spec.rate_hz, "chunk.arms": list(spec.arms)}
    params.update({f"executor.{k}": v for k, v in executor.items()})
    node = ros.make(ChunkExecutorNode, params=params)
    h = ros.add(PoseHarness(spec, ros.context))
    ros.spin()
    _wait_discovery(node, h)
    return node, h


def test_home_moves_back_within_the_stop_limits_and_holds_at_home(ros):
    node, h = _make(ros, autostart=False, diagnostics_period_s=0.05, max_velocity=list(VMAX))
    h.publish_pose = True
    _run(node, h, 5)  # anchored on HOME: that is the home pose
    h.measured["arm"] = AWAY
    assert h.call(T.EXECUTOR_RESET).success
    _run(node, h, 5)  # re-anchored on the displaced measured pose
    with h.lock:
        t_away, p_away, _, q_away = h.cmds["arm"][-1]
    np.testing.assert_allclose(p_away, AWAY.position, atol=1e-12)
    assert _angle(q_away, AWAY.quat_xyzw) < 1e-9
    h.measured["arm"] = HOME  # (the harness's arm follows; move_to plans from the command anyway)

    res = h.call(T.EXECUTOR_HOME)
    assert res.success, res.message
    duration = parse_home_reply(res.message)
    t_call = h.sim
    # (a rest-to-rest move of 0.23 m at 0.2 m/s, 1 m/s^2 and 0.6 rad at 0.5 rad/s, 2 rad/s^2)
    assert 1.2 < duration < 5.0, duration
    _run(node, h, 3)
    _diag(h, lambda d: d["state"] == "moving", "diagnostics: moving")
    _run(node, h, int(math.ceil((duration + 0.5) * RATE)))
    _diag(h, lambda d: d["state"] == "holding" and d["waiting_for_pose"] == "false",
          "diagnostics: holding after the move")

    with h.lock:
        cmds = [c for c in h.cmds["arm"] if c[0] >= t_away]
    t = np.array([c[0] for c in cmds])
    p = np.array([c[1] for c in cmds])[:, None, :]
    q = np.array([c[3] for c in cmds])[:, None, :]
    cfg = node.cfg.executor
    limits = Limits(np.asarray(cfg.max_velocity, float), np.asarray(cfg.stop_max_acceleration, float),
                    np.asarray(cfg.max_jerk, float), np.asarray(cfg.workspace_min, float),
                    np.asarray(cfg.workspace_max, float))
    bad = check_commands(t, p, q, limits, from_rest=True, rel_tol=1e-6, abs_tol=1e-9)
    bad = [v for v in bad if v.quantity in ("velocity", "acceleration", "workspace", "time")]
    assert not bad, "\n".join(map(str, bad[:10]))
    # it moved (not a jump): half-way through it is well away from both ends
    mid = int(np.argmin(np.abs(t - (t_call + duration / 2))))
    assert 0.02 < np.linalg.norm(p[mid, 0] - HOME.position) < 0.2
    # some axis reaches its velocity limit (the move cruises), so the check is not vacuous
    h_t = np.diff(t)[:, None]
    v = np.concatenate([np.diff(p[:, 0], axis=0) / h_t, rel_rotvec(q[1:, 0], q[:-1, 0]) / h_t], 1)
    ratio = (np.abs(v) / np.asarray(VMAX)).max()
    assert ratio > 0.9, ratio
    # done at the planned duration, then holding exactly at home
    done = t >= t_call + duration + 1.5 / RATE
    assert done.sum() >= 10
    np.testing.assert_allclose(p[done, 0], np.broadcast_to(HOME.position, (done.sum(), 3)), atol=1e-9)
    assert max(_angle(x, HOME.quat_xyzw) for x in q[done, 0]) < 1e-9
    moving = t < t_call + duration - 1.5 / RATE
    assert np.linalg.norm(p[moving, 0][-1] - HOME.position) > 1e-6  # not there before its time
    assert node.core.state == "holding"


def test_home_before_any_pose_or_while_waiting_fails_naming_why(ros):
    node, h = _make(ros, autostart=False)
    _run(node, h, 3, commanding=False)
    res = h.call(T.EXECUTOR_HOME)
    assert not res.success
    assert "no home pose yet" in res.message and "'arm'" in res.message, res.message
    assert not h.cmds["arm"]  # nothing commanded

    h.publish_pose = True
    _run(node, h, 3)
    assert h.call(T.EXECUTOR_RESET).success
    h.publish_pose = False
    res = h.call(T.EXECUTOR_HOME)
    assert not res.success and "waiting for measured poses" in res.message, res.message


def _first_after(h: PoseHarness, arm: str, t: float):
    with h.lock:
        return next(c for c in h.cmds[arm] if c[0] > t)


def test_reset_reanchors_only_on_poses_stamped_after_it(ros):
    node, h = _make(ros, arms=("left", "right"), autostart=False)
    h.publish_pose = True
    _run(node, h, 3)  # anchored on HOME
    t_reset = h.sim
    assert h.call(T.EXECUTOR_RESET).success
    # a pre-reset sample stamped at the reset time arrives late (in flight across the reset)
    for a in h.spec.arms:
        h.pose_pub[a].publish(pose_to_msg(HOME, t_reset, "base"))
    h.measured = {a: None for a in h.spec.arms}

    def late_poses_read() -> bool:  # the node reads poses at its ticks (polled_inputs)
        _run(node, h, 1, commanding=False)
        return all(a in node._measured.poses for a in h.spec.arms)
    wait_for(late_poses_read, what="the late poses read by a tick of the node")
    away_l = Pose(HOME.position + [0.0, 0.1, 0.0], HOME.quat_xyzw)
    away_r = Pose(HOME.position + [0.0, -0.1, 0.0], HOME.quat_xyzw)
    h.measured = {"left": away_l, "right": None}  # the right arm's fresh pose comes a tick later
    _run(node, h, 1, commanding=False)
    h.measured = {"left": away_l, "right": away_r}
    _run(node, h, 3)
    for arm, pose in (("left", away_l), ("right", away_r)):
        stamp, p, _, q = _first_after(h, arm, t_reset)
        np.testing.assert_allclose(p, pose.position, atol=1e-12, err_msg=(
            f"{arm}: first command after the reset (at {stamp:.3f} s) is not the new measured pose"))
        assert _angle(q, pose.quat_xyzw) < 1e-9


def test_suspend_commands_nothing_until_reset(ros):
    node, h = _make(ros, autostart=False, diagnostics_period_s=0.05)
    h.publish_pose = True
    _run(node, h, 3)
    t_suspend = h.sim
    assert h.call(T.EXECUTOR_SUSPEND).success
    assert not h.call(T.EXECUTOR_HOME).success  # nothing to move from
    h.measured["arm"] = AWAY  # e.g. the simulator teleports meanwhile
    _run(node, h, 10, commanding=False)
    with h.lock:
        assert not [c for c in h.cmds["arm"] if c[0] > t_suspend], "commanded while suspended"
    _diag(h, lambda d: d["suspended"] == "true" and d["state"] == "idle",
          "diagnostics: suspended, idle")
    t_reset = h.sim
    assert h.call(T.EXECUTOR_RESET).success
    _run(node, h, 3)
    stamp, p, _, q = _first_after(h, "arm", t_reset)
    np.testing.assert_allclose(p, AWAY.position, atol=1e-12)
    assert _angle(q, AWAY.quat_xyzw) < 1e-9
    _diag(h, lambda d: d["suspended"] == "false" and d["state"] == "holding",
          "diagnostics: anchored again, holding")

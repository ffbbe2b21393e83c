"""pinocchio kinematics: FK agrees with MuJoCo's, DLS IK converges, limits and errors."""
from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from vla_contracts.poses import Pose
from robot_drivers.kinematics import ArmKinematics, IKSettings, KinematicsError
from robot_drivers.mujoco_sim.presets import get_preset


@pytest.fixture(scope="module", params=["panda", "z1"])
def kin(request):
    p = get_preset(request.param)
    return ArmKinematics.from_urdf(p.urdf_path(), p.ee_frame, posture=np.array(p.home),
                                   tcp_xyz=p.tool_xyz, tcp_rpy=p.tool_rpy), p


def test_locks_non_arm_joints(kin):
    k, p = kin
    assert k.nq == len(p.home)
    assert not any("finger" in n or "Gripper" in n for n in k.joint_names)


def test_jacobian_matches_finite_differences(kin):
    k, p = kin
    q = np.array(p.home) + 0.05
    J = k.jacobian(q)
    eps = 1e-6
    for i in range(k.nq):
        dq = np.zeros(k.nq)
        dq[i] = eps
        num = pin.log6(k.fk_se3(q).actInv(k.fk_se3(q + dq))).vector / eps  # local twist
        R = k.fk_se3(q).rotation
        local = np.concatenate([R.T @ J[:3, i], R.T @ J[3:, i]])
        np.testing.assert_allclose(num, local, atol=1e-4)


def test_ik_converges_to_reachable_targets(kin):
    k, p = kin
    rng = np.random.default_rng(0)
    q0 = np.array(p.home)
    for _ in range(5):
        q_goal = np.clip(q0 + rng.uniform(-0.15, 0.15, k.nq), k.lower, k.upper)
        target = k.fk(q_goal)
        q = q0.copy()
        for _ in range(40):
            q = k.solve_ik(q, target, 1 / 30)
        err = k.pose_error(q, target)
        assert np.linalg.norm(err[:3]) < 1e-4 and np.linalg.norm(err[3:]) < 1e-3


def test_ik_step_respects_limits_and_velocity(kin):
    k, p = kin
    q = np.array(p.home)
    far = Pose(np.array([5.0, 5.0, 5.0]), np.array([0, 0, 0, 1.0]))
    dt = 1 / 30
    for _ in range(200):
        q_next = k.ik_step(q, far, dt)
        assert np.all(np.abs(q_next - q) <= k.velocity_limit * dt + 1e-9)
        assert np.all(q_next >= k.lower) and np.all(q_next <= k.upper)
        q = q_next


def test_nullspace_posture_does_not_move_the_ee():
    p = get_preset("panda")
    posture = np.array(p.home) + np.array([0.4, 0, 0, 0, 0, 0, 0])
    k = ArmKinematics.from_urdf(p.urdf_path(), p.ee_frame, posture=posture,
                                settings=IKSettings(posture_gain=0.2))
    q = np.array(p.home)
    target = k.fk(q)
    for _ in range(30):
        q = k.ik_step(q, target, 1 / 30)
    assert np.linalg.norm(k.pose_error(q, target)[:3]) < 1e-4
    assert np.linalg.norm(q - np.array(p.home)) > 0.05  # redundancy was used


def test_errors_name_the_problem(tmp_path):
    p = get_preset("panda")
    with pytest.raises(KinematicsError, match="does not exist"):
        ArmKinematics.from_urdf(tmp_path / "nope.urdf", "x")
    with pytest.raises(KinematicsError, match="links: .*panda_hand"):
        ArmKinematics.from_urdf(p.urdf_path(), "no_such_link")
    k = ArmKinematics.from_urdf(p.urdf_path(), p.ee_frame)
    with pytest.raises(KinematicsError, match="7 joints"):
        k.fk(np.zeros(6))


def test_fk_quat_ref_picks_the_hemisphere():
    p = get_preset("panda")
    k = ArmKinematics.from_urdf(p.urdf_path(), p.ee_frame)
    q = np.array(p.home)
    plain = k.fk(q).quat_xyzw
    assert plain[3] >= 0
    flipped = k.fk(q, quat_ref=-plain).quat_xyzw
    np.testing.assert_allclose(flipped, -plain)
    np.testing.assert_allclose(k.fk(q, quat_ref=plain).quat_xyzw, plain)

"""MuJoCo stand-in: EE circle tracking (Franka, 6-DoF), cameras, lock-step determinism,
dual-arm scene from one config, faults and recovery, MuJoCo/pinocchio agreement."""
from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest

from hermite_vla_ros.config import load_config
from robot_drivers.base import DriverError
from vla_contracts.poses import EETarget, Pose
from robot_drivers.registry import create_driver


def _driver(platform: str, **mujoco_overrides):
    cfg = load_config(platform)
    drv_cfg = cfg.driver
    if mujoco_overrides:
        drv_cfg = dataclasses.replace(
            drv_cfg, mujoco=dataclasses.replace(drv_cfg.mujoco, **mujoco_overrides))
    drv = create_driver(drv_cfg, cfg.chunk.arms)
    drv.connect()
    return drv, cfg


def _circle(drv, arms, radius, period, n_ticks, plane):
    start = {a: drv.read_state().arms[a].ee_pose for a in arms}
    errs = []
    for k in range(n_ticks):
        phase = 2 * np.pi * (k + 1) * drv.control_period / period
        u, v = radius * np.sin(phase), radius * (1 - np.cos(phase))
        off = np.array([-v, u, 0.0]) if plane == "xy" else np.array([0.0, u, v])
        targets = {a: EETarget(Pose(start[a].position + off, start[a].quat_xyzw), 0.0)
                   for a in arms}
        drv.command(targets)
        drv.step()
        st = drv.read_state()
        errs.append([np.linalg.norm(st.arms[a].ee_pose.position - targets[a].pose.position)
                     for a in arms])
    return np.sqrt(np.mean(np.square(errs), axis=0))


@pytest.mark.parametrize("platform,plane", [("franka_sim", "yz"), ("cybopal_sim", "xy")])
def test_tracks_ee_circle_within_2mm_rms(platform, plane):
    drv, cfg = _driver(platform, cameras=())
    try:
        rms = _circle(drv, cfg.chunk.arms, radius=0.06, period=4.0, n_ticks=150, plane=plane)
        assert np.all(rms < 0.002), f"{platform}: EE circle RMS error {rms * 1e3} mm"
        assert drv.fault is None
    finally:
        drv.close()


def test_tracks_ee_circle_with_the_ur5_preset():
    drv, _ = _driver("cybopal_sim", cameras=(), robot="ur5")
    try:
        assert drv.kin["arm"].joint_names[0] == "shoulder_pan_joint"
        rms = _circle(drv, ("arm",), radius=0.06, period=4.0, n_ticks=150, plane="yz")
        assert np.all(rms < 0.002), rms
    finally:
        drv.close()


def test_urdf_path_points_at_another_arm(tmp_path):
    """A user's own URDF (here: a copy of the Z1's) with its frame, home and TCP."""
    import shutil

    from robot_drivers.mujoco_sim.presets import get_preset

    z1 = get_preset("z1")
    vendor = tmp_path / "vendor_arm.urdf"
    shutil.copy(z1.urdf_path(), vendor)
    drv, _ = _driver("franka_sim", cameras=(), urdf_path=str(vendor), ee_frame="link06",
                     home=z1.home, tcp_xyz=(0.051 + 0.09, 0.0, 0.0), tcp_rpy=z1.tool_rpy)
    try:
        st = drv.read_state().arms["arm"]
        assert st.joint_names == ("joint1", "joint2", "joint3", "joint4", "joint5", "joint6")
        ref, _ = _driver("cybopal_sim", cameras=())
        # same arm, same TCP (link06 + 0.051 m is the Z1's gripperStator frame): same pose
        np.testing.assert_allclose(st.ee_pose.position,
                                   ref.read_state().arms["arm"].ee_pose.position, atol=1e-9)
        ref.close()
        with pytest.raises(DriverError, match="7 joints|6 joints"):
            bad, _ = _driver("franka_sim", cameras=(), urdf_path=str(vendor),
                             ee_frame="link06", home=(0.0,) * 7)
    finally:
        drv.close()


@pytest.mark.parametrize("platform", ["bimanual_sim", "arx_sim"])
def test_dual_arm_scene_drives_both_arms_from_one_config(platform):
    drv, cfg = _driver(platform, cameras=("scene", "wrist"))
    try:
        assert drv.arms == ("left", "right")
        state = drv.read_state()
        names = state.arms["left"].joint_names + state.arms["right"].joint_names
        assert len(set(names)) == len(names) and names[0].startswith("left_")
        rms = _circle(drv, ("left", "right"), radius=0.05, period=4.0, n_ticks=90, plane="xy")
        assert np.all(rms < 0.002), rms
        moved = drv.read_state()
        for a in ("left", "right"):  # both really moved (half a circle away from the start)
            assert np.linalg.norm(moved.arms[a].ee_pose.position
                                  - state.arms[a].ee_pose.position) > 0.05
        assert set(drv.read_cameras()) == {"scene", "left_wrist", "right_wrist"}
        with pytest.raises(DriverError, match="left"):
            drv.command({"arm": EETarget(state.arms["left"].ee_pose, 0.0)})
    finally:
        drv.close()


def test_cameras_give_frames_of_the_configured_size():
    drv, _ = _driver("franka_sim", camera_width=64, camera_height=48, camera_hz=10.0)
    try:
        frames = drv.read_cameras()
        assert set(frames) == {"scene", "wrist"}
        for f in frames.values():
            assert f.rgb.shape == (48, 64, 3) and f.rgb.dtype == np.uint8
            assert f.rgb.std() > 5  # a rendered scene, not a blank frame
        assert not np.array_equal(frames["scene"].rgb, frames["wrist"].rgb)
        drv.step()
        again = drv.read_cameras()  # 1/30 s later: below the 10 Hz camera rate, same frame
        assert again["scene"].stamp == frames["scene"].stamp
        for _ in range(3):
            drv.step()
        later = drv.read_cameras()
        assert later["scene"].stamp == pytest.approx(4 / 30)
    finally:
        drv.close()


def _rollout(seed: int, n: int = 45) -> list[np.ndarray]:
    drv, _ = _driver("franka_sim", cameras=())
    try:
        drv.reset_episode(seed)
        p0 = drv.read_state().arms["arm"].ee_pose
        out = []
        for k in range(n):
            target = Pose(p0.position + np.array([0.0, 0.002 * k, -0.002 * k]), p0.quat_xyzw)
            drv.command({"arm": EETarget(target, 1.0 if k > 20 else 0.0)})
            drv.step()
            out.append(drv.data.qpos.copy())
            out.append(drv.data.qvel.copy())
        return out
    finally:
        drv.close()


def test_lockstep_is_bit_for_bit_repeatable():
    a, b, c = _rollout(5), _rollout(5), _rollout(6)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not all(np.array_equal(x, y) for x, y in zip(a, c))  # the seed matters


def test_seed_randomises_the_scene_and_reset_restores_home():
    drv, _ = _driver("franka_sim", cameras=())
    try:
        drv.reset_episode(1)
        p1 = drv.object_poses()
        home = drv.read_state().arms["arm"].joint_positions
        drv.reset_episode(2)
        p2 = drv.object_poses()
        assert np.linalg.norm(p1["pot"].position - p2["pot"].position) > 1e-3
        drv.reset_episode(1)
        np.testing.assert_array_equal(drv.object_poses()["block"].position, p1["block"].position)
        np.testing.assert_array_equal(drv.read_state().arms["arm"].joint_positions, home)
        assert drv.sim_time == 0.0 and drv.task_status().stages_done == 0
    finally:
        drv.close()


def test_workspace_and_bad_targets_fault_then_recover():
    drv, cfg = _driver("franka_sim", cameras=())
    try:
        p0 = drv.read_state().arms["arm"].ee_pose
        outside = Pose(np.array([0.45, 0.0, -0.3]), p0.quat_xyzw)
        drv.command({"arm": EETarget(outside, 0.0)})
        assert drv.fault is not None and drv.fault.code == "workspace"
        assert "z=-0.3000" in drv.fault.reason
        for _ in range(10):
            drv.step()
        held = drv.read_state().arms["arm"].ee_pose.position
        assert np.linalg.norm(held - p0.position) < 1e-3  # held, never went down
        drv.recover()
        assert drv.fault is None
        goal = Pose(p0.position + np.array([0.0, 0.0, 0.03]), p0.quat_xyzw)
        for _ in range(20):
            drv.command({"arm": EETarget(goal, 0.0)})
            drv.step()
        assert np.linalg.norm(drv.read_state().arms["arm"].ee_pose.position
                              - goal.position) < 1e-3  # motion resumed
        drv.command({"arm": EETarget(Pose(p0.position, np.array([0, 0, 0, 2.0])), 0.0)})
        assert drv.fault.code == "bad_target" and "unit quaternion" in drv.fault.reason
    finally:
        drv.close()


def test_mujoco_tcp_site_matches_pinocchio_fk():
    drv, _ = _driver("cybopal_sim", cameras=())
    try:
        drv.command({"arm": EETarget(drv.read_state().arms["arm"].ee_pose, 0.0)})
        for _ in range(5):
            drv.step()
        st = drv.read_state().arms["arm"]
        sid = mujoco.mj_name2id(drv.model, mujoco.mjtObj.mjOBJ_SITE, "arm_tcp")
        np.testing.assert_allclose(drv.data.site_xpos[sid] - drv.base_position("arm"),
                                   st.ee_pose.position, atol=1e-9)
    finally:
        drv.close()


def test_bad_config_values_are_rejected_with_the_allowed_values():
    from hermite_vla_ros.config import ConfigError, from_mapping

    with pytest.raises(ConfigError, match="panda"):
        from_mapping({"driver": {"mujoco": {"robot": "kuka"}}})
    with pytest.raises(ConfigError, match="integer multiple"):
        from_mapping({"driver": {"mujoco": {"physics_hz": 500.0}}})
    with pytest.raises(ConfigError, match="scene"):
        from_mapping({"driver": {"mujoco": {"cameras": ["top"]}}})
    with pytest.raises(DriverError, match="supported layouts"):
        create_driver(load_config("franka_sim").driver, ("a", "b", "c"))


def test_realtime_clock_paces_steps_to_the_wall_clock():
    import time

    drv, _ = _driver("franka_sim", cameras=(), clock="realtime")
    try:
        drv.reset_episode(0)
        t0 = time.monotonic()
        for _ in range(6):
            drv.step()
        assert time.monotonic() - t0 >= 6 * drv.control_period - 0.01
        assert drv.sim_time == pytest.approx(6 * drv.control_period)
    finally:
        drv.close()


def test_diverged_physics_is_a_fault_until_reset():
    drv, _ = _driver("franka_sim", cameras=())
    try:
        drv.data.qvel[5] = float("inf")  # what an exploding contact would leave behind
        drv.step()
        assert drv.fault is not None and drv.fault.code == "simulation"
        drv.reset_episode(0)
        drv.step()
        assert drv.fault is None
    finally:
        drv.close()


def test_measured_quaternion_does_not_flip_sign_around_tool_down():
    from scipy.spatial.transform import Rotation

    drv, _ = _driver("franka_sim", cameras=())
    try:
        home = drv.read_state().arms["arm"].ee_pose
        quats = []
        for ang in np.linspace(-0.15, 0.15, 7):  # tilt through the w = 0 crossing of "down"
            rot = Rotation.from_rotvec([ang, 0, 0]) * Rotation.from_quat(home.quat_xyzw)
            for _ in range(15):
                drv.command({"arm": EETarget(Pose(home.position, rot.as_quat()), 0.0)})
                drv.step()
            q = drv.read_state().arms["arm"].ee_pose.quat_xyzw
            assert abs(abs(q @ rot.as_quat()) - 1) < 1e-4  # reached the commanded tilt
            quats.append(q)
        steps = np.linalg.norm(np.diff(quats, axis=0), axis=1)
        assert np.all(steps < 0.1), steps  # continuous: no jump to the antipode
    finally:
        drv.close()

"""ARX backend against a fake of the one SDK class that needs hardware.

The installed vendor SDK (``arx5-interface``) supplies everything that runs without an arm:
``EEFState``, ``JointState``, ``Gain``, the config factories and ``Arx5Solver`` (its real
FK/IK on the X5 URDF). Only ``Arx5CartesianController`` - which opens a CAN socket - is faked,
implementing exactly the calls ``robot_drivers/arx_driver.py`` makes, with the SDK's own
behaviour: IK via multi-trial solves clipped to joint limits, a linear joint interpolator
overridden by each ``set_eef_cmd`` (``override_waypoint``), damping gains until
``reset_to_home``, and a timestamp clock from construction.
"""
from __future__ import annotations

import sys
import time
import types

import numpy as np
import pytest

arx5 = pytest.importorskip("arx5_interface")

from robot_drivers.arx_driver import ArxDriver, import_sdk, pose6d_to_pose  # noqa: E402
from robot_drivers.backend_configs import ArxConfig  # noqa: E402
from robot_drivers.base import DriverError, Pose  # noqa: E402
from vla_contracts.poses import EETarget
from robot_drivers.config import DriverConfig  # noqa: E402
from robot_drivers.registry import create_driver  # noqa: E402
from robot_drivers.workspace import WorkspaceBox  # noqa: E402

pytestmark = pytest.mark.timeout(60)


class FakeCartesianController:
    """Arx5CartesianController without the CAN bus (interfaces listed in ``present`` exist)."""

    present: set[str] = {"can0", "can1"}

    def __init__(self, model: str, interface_name: str) -> None:
        if interface_name not in self.present:
            # the real SDK's message for a missing adapter
            raise RuntimeError(f"Failed to open USB-CAN adapter with interface name {interface_name}")
        self._rc = arx5.RobotConfigFactory.get_instance().get_config(model)
        self._cc = arx5.ControllerConfigFactory.get_instance().get_config(
            "cartesian_controller", self._rc.joint_dof)
        rc = self._rc
        self._solver = arx5.Arx5Solver(rc.urdf_path, rc.joint_dof, rc.joint_pos_min,
                                       rc.joint_pos_max, rc.base_link_name, rc.eef_link_name,
                                       rc.gravity_vector)
        self._t0 = time.monotonic()
        self._q = np.full(rc.joint_dof, 0.01)  # powered-on arm, near zero
        self._g = 0.0
        self._from = (self.get_timestamp(), self._q.copy(), self._g)
        self._to = self._from
        self._gain = arx5.Gain(np.zeros(rc.joint_dof), np.asarray(self._cc.default_kd), 0.0, 0.0)
        self.commands = 0

    # --- clock and interpolation (SDK: JointStateInterpolator, linear) ---
    def get_timestamp(self) -> float:
        return time.monotonic() - self._t0

    def _advance(self) -> None:
        t = self.get_timestamp()
        (t0, q0, g0), (t1, q1, g1) = self._from, self._to
        a = 1.0 if t >= t1 or t1 <= t0 else max(0.0, (t - t0) / (t1 - t0))
        if np.any(self.get_gain().kp()):  # damping (kp = 0) does not track commands
            self._q = q0 + a * (q1 - q0)
            self._g = g0 + a * (g1 - g0)

    def _override(self, q: np.ndarray, g: float, t_end: float) -> None:
        self._advance()
        now = self.get_timestamp()
        self._from = (now, self._q.copy(), self._g)
        self._to = (max(t_end, now + 1e-3), np.asarray(q, dtype=float), float(g))

    # --- the SDK calls the backend makes ---
    def get_robot_config(self):
        return self._rc

    def get_gain(self):
        return self._gain

    def reset_to_home(self) -> None:
        self._gain = arx5.Gain(np.asarray(self._cc.default_kp), np.asarray(self._cc.default_kd),
                               self._cc.default_gripper_kp, self._cc.default_gripper_kd)
        self._override(np.zeros(self._rc.joint_dof), 0.0, self.get_timestamp() + 0.05)
        time.sleep(0.06)

    def get_joint_state(self):
        self._advance()
        js = arx5.JointState(self._q.copy(), np.zeros_like(self._q), np.zeros_like(self._q), self._g)
        js.timestamp = self.get_timestamp()
        return js

    def get_eef_state(self):
        js = self.get_joint_state()
        eef = arx5.EEFState(self._solver.forward_kinematics(js.pos()), js.gripper_pos)
        eef.timestamp = js.timestamp
        return eef

    def multi_trial_ik(self, pose_6d, current_joint_pos, additional_trial_num):
        rc = self._rc
        best = None
        for init in (np.asarray(current_joint_pos, dtype=float), np.zeros(rc.joint_dof)):
            status, q = self._solver.inverse_kinematics(np.asarray(pose_6d, dtype=float), init)
            inside = np.all(q < rc.joint_pos_max) and np.all(q > rc.joint_pos_min)
            status = -9 if status == 0 and not inside else status
            with np.errstate(over="ignore", invalid="ignore"):  # a diverged solve: huge q
                dist = float(np.linalg.norm(q - current_joint_pos))
            if best is None or dist < best[2]:
                best = (int(status), q, dist)
        return best[0], np.clip(best[1], rc.joint_pos_min, rc.joint_pos_max)

    def set_eef_cmd(self, cmd) -> None:
        _, q = self.multi_trial_ik(cmd.pose_6d(), self.get_joint_state().pos(), 0)
        t = cmd.timestamp or self.get_timestamp() + self._cc.default_preview_time
        self._override(q, cmd.gripper_pos, t)
        self.commands += 1

    # --- test hook (not SDK): what _enter_emergency_state does to the gains ---
    def trip_over_current(self) -> None:
        self._gain = arx5.Gain(np.zeros(self._rc.joint_dof), np.asarray(self._cc.default_kd), 0.0, 0.0)


def _fake_sdk() -> types.SimpleNamespace:
    names = ("EEFState", "JointState", "Gain", "RobotConfigFactory", "ControllerConfigFactory",
             "Arx5Solver")
    ns = types.SimpleNamespace(**{n: getattr(arx5, n) for n in names})
    ns.Arx5CartesianController = FakeCartesianController
    return ns


def _driver(arms=("arm",), interfaces=("can0",), box=None) -> ArxDriver:
    drv = ArxDriver(arms=arms, config=ArxConfig(model="X5", interfaces=interfaces),
                    workspace=box or WorkspaceBox(), sdk=_fake_sdk())
    drv.connect()
    return drv


def _track(drv, targets, seconds=2.0, tol=0.002):
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        drv.command(targets)
        time.sleep(1 / 30)
        st = drv.read_state()
        errs = [np.linalg.norm(st.arms[a].ee_pose.position - t.pose.position) for a, t in targets.items()]
        grip = [abs(st.arms[a].gripper - t.gripper) for a, t in targets.items()]
        if max(errs) < tol and max(grip) < 0.02:
            break
    return max(errs)


def test_pose6d_convention_matches_pinocchio_fk():
    pin = pytest.importorskip("pinocchio")
    rc = arx5.RobotConfigFactory.get_instance().get_config("X5")
    solver = arx5.Arx5Solver(rc.urdf_path, rc.joint_dof, rc.joint_pos_min, rc.joint_pos_max,
                             rc.base_link_name, rc.eef_link_name, rc.gravity_vector)
    q = np.array([0.3, 0.8, 0.9, -0.4, 0.5, 0.7])
    pose = pose6d_to_pose(solver.forward_kinematics(q))
    model = pin.buildModelFromUrdf(rc.urdf_path)
    data = model.createData()
    qq = np.zeros(model.nq)
    qq[:6] = q
    pin.framesForwardKinematics(model, data, qq)
    ref = data.oMf[model.getFrameId(rc.eef_link_name)]
    assert np.allclose(pose.position, ref.translation, atol=1e-9)
    assert np.allclose(pin.Quaternion(ref.rotation).coeffs(), pose.quat_xyzw, atol=1e-9) or \
        np.allclose(pin.Quaternion(ref.rotation).coeffs(), -pose.quat_xyzw, atol=1e-9)


def test_moves_to_cartesian_target_and_gripper():
    drv = _driver()
    s0 = drv.read_state().arms["arm"]
    assert s0.joint_names == tuple(f"arm_joint{i}" for i in range(1, 7))
    goal = s0.ee_pose.position + np.array([0.03, -0.02, 0.04])
    err = _track(drv, {"arm": EETarget(Pose(goal, s0.ee_pose.quat_xyzw), 0.0)})
    st = drv.read_state().arms["arm"]
    assert drv.fault is None and err < 0.002, err
    assert st.gripper == pytest.approx(0.0, abs=0.02)  # 0 = open: SDK width = gripper_width
    assert np.linalg.norm(st.joint_positions - s0.joint_positions) > 0.01
    drv.close()


def test_workspace_and_ik_faults_then_recovery():
    drv = _driver(box=WorkspaceBox(lower=(0.0, -0.4, -0.1), upper=(0.5, 0.4, 0.5)))
    st = drv.read_state().arms["arm"]
    p0, q0 = st.ee_pose.position.copy(), st.ee_pose.quat_xyzw.copy()
    n0 = drv._arms["arm"].ctrl.commands
    drv.command({"arm": EETarget(Pose(np.array([0.7, 0.0, 0.2]), q0), 0.0)})
    assert drv.fault.code == "workspace" and "x=0.7000" in drv.fault.reason
    drv.command({"arm": EETarget(Pose(p0 + [0.02, 0, 0], q0), 0.0)})  # ignored while faulted
    assert drv._arms["arm"].ctrl.commands == n0
    drv.recover()
    # inside the box but beyond the X5's reach: the SDK's IK fails -> fault, arm not commanded
    drv.command({"arm": EETarget(Pose(np.array([0.49, 0.39, 0.49]), q0), 0.0)})
    assert drv.fault.code == "arx_ik" and "not reachable" in drv.fault.reason
    assert drv._arms["arm"].ctrl.commands == n0
    drv.recover()
    assert _track(drv, {"arm": EETarget(Pose(p0 + [0.02, 0, 0], q0), 0.0)}) < 0.002
    drv.close()


def test_emergency_damping_is_a_fault_and_recover_reconnects():
    drv = _driver()
    st = drv.read_state().arms["arm"]
    old = drv._arms["arm"].ctrl
    old.trip_over_current()
    drv.read_state()
    assert drv.fault.code == "arx_emergency" and "damping" in drv.fault.reason
    drv.recover()
    assert drv.fault is None and drv._arms["arm"].ctrl is not old
    goal = st.ee_pose.position + np.array([0.0, 0.02, 0.0])
    assert _track(drv, {"arm": EETarget(Pose(goal, st.ee_pose.quat_xyzw), 0.0)}) < 0.002
    drv.close()


def test_dual_arm_and_missing_interface():
    drv = _driver(arms=("left", "right"), interfaces=("can0", "can1"))
    st = drv.read_state()
    targets = {a: EETarget(Pose(st.arms[a].ee_pose.position + [0.0, 0.0, 0.02 * (i + 1)],
                                st.arms[a].ee_pose.quat_xyzw), 1.0)
               for i, a in enumerate(("left", "right"))}
    assert _track(drv, targets) < 0.002
    assert drv.read_state().arms["right"].gripper > 0.95  # 1 = closed: SDK width 0
    drv.close()
    with pytest.raises(DriverError, match=r"'right'.*'can7'.*ip link show can7"):
        _driver(arms=("left", "right"), interfaces=("can0", "can7"))
    with pytest.raises(DriverError, match="one CAN interface per arm"):
        ArxDriver(arms=("left", "right"), config=ArxConfig(interfaces=("can0",)))


def test_real_sdk_without_hardware_names_the_interface():
    """The real SDK (no fake): no CAN adapter on this machine -> a clear DriverError."""
    cfg = DriverConfig(backend="arx", arx=ArxConfig(interfaces=("hvr_no_such_can",)))
    drv = create_driver(cfg, ("arm",))
    with pytest.raises(DriverError, match="hvr_no_such_can"):
        drv.connect()


def test_missing_sdk_names_the_package(monkeypatch):
    monkeypatch.setitem(sys.modules, "arx5_interface", None)  # makes `import` raise ImportError
    with pytest.raises(DriverError, match="pip install arx5-interface"):
        import_sdk()

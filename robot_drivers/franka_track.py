"""Circle-tracking measurement of the Franka backend's stream forms against franky-sim.

franky-sim (MuJoCo FR3) serves libfranka's real protocol on a private loopback address in
this process; a :class:`~robot_drivers.franka_driver.FrankaDriver` connects to it as to a
robot and is streamed a circle at ``rate_hz`` (a target per tick, due one tick later, as the
executor streams). franky-sim steps its 1 kHz loop in Python and runs slower than real time
on a loaded machine, so the stream is paced by the simulator's clock (the robot's time) and
the driver is given that clock. At every 1 ms simulator step two things are recorded:
franky's Cartesian command as the simulated robot receives it (pose, or velocity for a
velocity motion, integrated), and the simulated joint positions (-> EE position by
franky-sim's URDF and TCP in a pinocchio model of our own).

Metrics (after ``settle_s`` of start-up), each against the circle at the same instant:
- ``cmd``: franky's command stream, what a stream form decides (a real FR3 servo tracks
  its command closely): (RMS mm, max mm, jerk RMS m/s^3, jerk max m/s^3). The command
  franky-sim applies in its step from t to t + 1 ms is franky's answer to the state of time
  t, the planned pose for t + 1 ms (libfranka's convention; checked by matching franky's
  own control signals against the simulator's record), so it is compared with the circle at
  t + ``COMMAND_LEAD_S`` (``cmd_unshifted_mm``: the RMS against the circle at t, as measured
  before). ``lag_ms`` is the mean along-path error over the speed (positive: behind),
  ``off_mm`` the RMS of the error across the path.
- ``arm``: the same for the simulated arm (franky-sim's joint PD lags its command by
  kv/kp = 0.1 s, and does not follow the 8 cm / 2 s circle at all).
- ``tick_rms_mm``: the EE pose franky reports, at the ticks (what tests sampled before; on
  franky-sim this aliases its last kinematics call, close to the command, not the arm).
- jerk: third differences of the position on a 10 ms grid (1 kHz samples averaged per
  10 ms, which removes the 1 ms quantisation).

Single runs scatter because of franky-sim: franky starts every replacing motion from the
commanded acceleration the robot reports, which franky-sim derives from its IK joint targets
(5 iterations from an arm that sags far from the command); near the top of the 8 cm / 2 s
circle it reports up to 24 m/s^2 (the circle's is 0.79) and the motion planned from it
swings 2-10 mm off for a few ticks, in a third to a half of the runs at
``relative_dynamics_factor`` 0.4 (every run at 0.3, none seen at 0.6 and 1.0). A real FR3
reports its command.

Used by ``scripts/franka_track_circle.py`` and test/test_franka_streaming.py.
"""
from __future__ import annotations

import os
import random
import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from robot_drivers.backend_configs import FrankaConfig
from robot_drivers.base import DriverError
from robot_drivers.franka_driver import FrankaDriver
from vla_contracts.poses import EETarget, Pose

JERK_GRID_S = 0.01
COMMAND_LEAD_S = 0.001  # franky's command at step t is its planned pose for t + 1 ms


@dataclass(frozen=True)
class TrackResult:
    """One circle run of one stream form (see the module docstring for the metrics).

    ``cmd`` and ``arm`` are (RMS mm, max mm, jerk RMS m/s^3, jerk max m/s^3) of franky's
    command stream and of the simulated arm; ``tick_rms_mm`` is the EE pose franky reports
    at the ticks (on franky-sim: its commanded pose, see the module docstring).
    """

    form: str
    cmd: tuple[float, float, float, float]
    arm: tuple[float, float, float, float]
    tick_rms_mm: float
    late_ms: tuple[float, float]  # command sent after its tick (robot time): median, max
    fault: str
    wall_s: float
    lag_ms: float = float("nan")  # mean along-path error of the command / speed
    off_mm: float = float("nan")  # RMS of the command's error across the path
    cmd_unshifted_mm: float = float("nan")  # command RMS against the circle at t (no lead)

    def line(self) -> str:
        def part(v: tuple[float, float, float, float]) -> str:
            return f"rms {v[0]:6.2f} max {v[1]:6.2f} mm jerk rms {v[2]:7.1f} max {v[3]:7.1f}"
        return (f"{self.form:12s} command: {part(self.cmd)} lag {self.lag_ms:5.2f} ms off "
                f"{self.off_mm:5.2f} mm | arm: {part(self.arm)} | "
                f"reported tick-rms {self.tick_rms_mm:5.2f} mm | late p50 {self.late_ms[0]:.1f} "
                f"max {self.late_ms[1]:.1f} ms  {self.fault or 'ok'} "
                f"({self.wall_s:.1f} s)")


class FrankySim:
    """franky-sim in this process: ``host`` to connect to, ``time`` its clock (s), and a
    recorder of the joint positions at every simulator step."""

    def __init__(self) -> None:
        import franky_sim
        from franky_sim.mujoco_simulator import MujocoSimulator

        rng = random.Random(os.getpid() + time.monotonic_ns())
        cands = [f"127.0.{rng.randint(1, 250)}.{rng.randint(2, 250)}" for _ in range(20)]
        self.sim = MujocoSimulator()
        self.sim.init()
        self.robot = self.sim.add_robot()
        self.server = franky_sim.SimulationServer(self.sim, hostname_candidates=cands)
        self.server.init()
        self.record: list[tuple[float, np.ndarray]] | None = None  # (s, joint positions rad)
        self.commands: list[tuple[float, str, np.ndarray]] | None = None  # (s, kind, xyz)
        self.sim.register_post_step_callback(self._on_step)  # one sample per simulated ms
        for kind in ("cartesian_position_control", "cartesian_velocity_control"):
            setattr(self.robot, kind, self._recording(kind, getattr(self.robot, kind)))
        self.server.run_async()
        self.host: str = self.robot.hostname

    def _recording(self, kind: str, inner: Any) -> Any:
        """Wrap the robot's Cartesian command entry point: record what franky commanded
        (pose position m, or linear velocity m/s) at every 1 ms control step."""
        def call(target: Any, *args: Any, **kwargs: Any) -> Any:
            if self.commands is not None:
                self.commands.append((float(self.sim.data.time), kind,
                                      np.array(target[:3], dtype=float)))
            return inner(target, *args, **kwargs)
        return call

    def _on_step(self, sim: Any) -> None:
        """After each physics step (simulator thread): its time and the joint positions."""
        if self.record is not None:
            self.record.append((float(sim.data.time), np.array(self.robot._get_state().q)))

    def ee_positions(self, qs: np.ndarray) -> np.ndarray:
        """TCP positions (m, base frame) of joint positions ``qs`` (N, 7): franky-sim's URDF
        and TCP offset in a pinocchio model of our own (the simulator's kinematics data is in
        use by its thread, and its FK results alias that data)."""
        import pinocchio as pin
        from franky_sim.base_simulator import RobotParameters
        from franky_sim.urdf import URDF_PATH

        model = pin.buildModelFromUrdf(str(URDF_PATH))
        data = model.createData()
        flange = model.frames[model.getFrameId("link8")]
        par = RobotParameters()
        tcp = flange.placement * pin.SE3(pin.rpy.rpyToMatrix(*par.ee_tcp_rpy),
                                         np.array(par.ee_tcp_xyz))
        out = np.empty((len(qs), 3))
        for i, q in enumerate(qs):
            pin.forwardKinematics(model, data, np.asarray(q, dtype=float))
            out[i] = (data.oMi[flange.parentJoint] * tcp).translation
        return out

    @property
    def time(self) -> float:
        return float(self.sim.data.time)

    def close(self) -> None:
        self.server.cleanup()
        self.sim.cleanup()


def _jerk(t: np.ndarray, p: np.ndarray) -> np.ndarray:
    """|jerk| (m/s^3) on a JERK_GRID_S grid of bin-averaged positions."""
    bins = np.floor((t - t[0]) / JERK_GRID_S).astype(int)
    n = int(bins.max())  # the last bin may be partial: drop it
    grid = np.array([p[bins == b].mean(axis=0) for b in range(n) if np.any(bins == b)])
    if len(grid) < 4:
        return np.zeros(1)
    d3 = grid[3:] - 3 * grid[2:-1] + 3 * grid[1:-2] - grid[:-3]
    return np.linalg.norm(d3, axis=1) / JERK_GRID_S ** 3


def _wait(fsim: FrankySim, seconds: float, drv: FrankaDriver) -> None:
    """Sleep ``seconds`` of robot time (or until the driver faults). Sleeps half the time
    left (0.2-2 ms): polling the simulator's clock every 0.5 ms took the interpreter lock
    from its 1 kHz thread often enough to make it miss franky's commands."""
    end = fsim.time + seconds
    while fsim.time < end and drv.fault is None:
        time.sleep(min(0.002, max(0.0002, 0.5 * (end - fsim.time))))


def _commanded(cmds: list[tuple[float, str, np.ndarray]], start: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
    """(times s, positions m) of franky's 1 kHz command stream; a velocity command is
    integrated over its 1 ms control step from the previous commanded position."""
    ts, ps, p = [], [], np.asarray(start, dtype=float)
    for t, kind, xyz in cmds:
        p = xyz if kind == "cartesian_position_control" else p + xyz * 1e-3
        ts.append(t)
        ps.append(p)
    return np.array(ts), np.array(ps)


def _stats(t: np.ndarray, p: np.ndarray, ref: np.ndarray) -> tuple[float, float, float, float]:
    """(RMS mm, max mm, jerk RMS m/s^3, jerk max m/s^3) of positions ``p`` against ``ref``."""
    err = np.linalg.norm(p - ref, axis=1)
    jerk = _jerk(t, p)
    return (float(np.sqrt(np.mean(err ** 2))) * 1e3, float(err.max()) * 1e3,
            float(np.sqrt(np.mean(jerk ** 2))), float(jerk.max()))


def track_circle(fsim: FrankySim, form: str, radius: float = 0.08, period_s: float = 2.0,
                 rate_hz: float = 30.0, duration_s: float = 4.0, settle_s: float = 1.0,
                 dynamics: float = 0.4, config: FrankaConfig | None = None) -> TrackResult:
    """Stream a ``radius`` m circle of ``period_s`` (y-z plane through the start pose, the
    arm starting on it at rest) for ``duration_s`` of robot time in ``form``; measure it.

    Raises:
        DriverError: the driver cannot connect to ``fsim``, or nothing was recorded.
    """
    cfg = replace(config or FrankaConfig(), host=fsim.host, gripper=False,
                  relative_dynamics_factor=dynamics, stream_form=form)
    drv = FrankaDriver(config=cfg, clock=lambda: fsim.time)
    wall0 = time.monotonic()
    drv.connect()
    try:
        st = drv.read_state().arms["arm"]
        c, q0 = st.ee_pose.position.copy(), st.ee_pose.quat_xyzw.copy()
        omega, dt = 2 * np.pi / period_s, 1.0 / rate_hz

        def circle(t: np.ndarray) -> np.ndarray:
            t = np.clip(np.atleast_1d(t), 0.0, None)[:, None]
            return c + radius * np.hstack([0 * t, np.sin(omega * t), 1 - np.cos(omega * t)])

        tick_err, late = [], []
        fsim.record, fsim.commands = [], []
        t0 = fsim.time
        for k in range(1, int(round(duration_s * rate_hz)) + 1):
            late.append(fsim.time - (t0 + (k - 1) * dt))
            drv.command({"arm": EETarget(Pose(circle(k * dt)[0], q0), 0.0)})
            _wait(fsim, t0 + k * dt - fsim.time, drv)  # one period of robot time
            if drv.fault is not None:
                break
            if k * dt > settle_s:
                p = drv.read_state().arms["arm"].ee_pose.position
                tick_err.append(float(np.linalg.norm(p - circle(k * dt)[0])))
        rec, cmds, fsim.record, fsim.commands = fsim.record, fsim.commands, None, None
        fault = "" if drv.fault is None else f"{drv.fault.code}: {drv.fault.reason}"
    finally:
        drv.close()
    ts = np.array([r[0] for r in rec]) - t0
    keep = (ts > settle_s) & (ts <= duration_s)
    tc, pc = _commanded(cmds, c)
    tc = tc - t0
    keep_c = (tc > settle_s) & (tc <= duration_s)
    if keep.sum() < 10 or keep_c.sum() < 10:
        raise DriverError(f"franky-sim recorded only {int(keep.sum())} steps and "
                          f"{int(keep_c.sum())} commands of the circle (fault: {fault or None})")
    arm = fsim.ee_positions(np.array([r[1] for r in rec])[keep])
    tk, pk = tc[keep_c], pc[keep_c]
    err = pk - circle(tk + COMMAND_LEAD_S)
    phase = omega * (tk + COMMAND_LEAD_S)
    along = np.sum(err * np.stack([0 * phase, np.cos(phase), np.sin(phase)], axis=1), axis=1)
    across = np.linalg.norm(err - along[:, None] * np.stack(
        [0 * phase, np.cos(phase), np.sin(phase)], axis=1), axis=1)
    return TrackResult(
        form=form, cmd=_stats(tk, pk, circle(tk + COMMAND_LEAD_S)),
        arm=_stats(ts[keep], arm, circle(ts[keep])),
        tick_rms_mm=float(np.sqrt(np.mean(np.square(tick_err)))) * 1e3 if tick_err
        else float("nan"), late_ms=(float(np.median(late)) * 1e3, float(np.max(late)) * 1e3),
        fault=fault, wall_s=time.monotonic() - wall0,
        lag_ms=float(-np.mean(along) / (radius * omega)) * 1e3,
        off_mm=float(np.sqrt(np.mean(across ** 2))) * 1e3,
        cmd_unshifted_mm=float(np.sqrt(np.mean(np.sum((pk - circle(tk)) ** 2, axis=1)))) * 1e3)


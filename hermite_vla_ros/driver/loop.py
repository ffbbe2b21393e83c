"""Pure core of driver_node (no rclpy): the stack clock, the tick loop (lock-step or real-time)
and the state its ``/diagnostics`` reports. The node is a thin shell that feeds commands in
and publishes what :meth:`DriverLoop.run` hands to its ``publish`` callback.

Clocking (docs/design.md "Clock domains"): the stack clock of a simulated backend is its sim
time plus an episode offset, so it never runs backwards across :meth:`DriverLoop.reset_episode`
(each episode starts one control period after the last tick of the previous one). In
lock-step (``driver.mujoco.clock: lockstep``) each tick publishes the state, waits until the
executor's command stamped at that sim time arrived for every arm (or
``driver.lockstep_wait_s`` passed), applies it and steps one control period, at most
``driver.real_time_factor`` x real time. A tick while no process publishes the commands (the
executor not started yet, or already gone; the node asks the ROS graph) and not commanded at
the previous tick steps without waiting. ``/diagnostics`` counts the lock-step ticks released
by their command, timed out (a commanding executor answered later than the wait) and idle
(nobody was going to answer, see :meth:`DriverLoop._gate`), and gives the gate's wall wait
(publish -> every arm's command, ms p50/p99/max over the last ``WAIT_WINDOW`` released ticks)
and when the command of a timed-out tick did arrive. With ``clock: realtime`` the driver paces
itself and the loop steps without waiting. Hardware backends tick on the wall clock at
``chunk.rate_hz`` and stamp with the node's ROS time. A command older than
``driver.command_timeout_s`` makes the arm hold its measured position
(:class:`~hermite_vla_ros.driver.tick.CommandBuffer`).
"""
from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable, Collection

import numpy as np

from hermite_vla_ros.config import StackConfig
from hermite_vla_ros.driver.tick import CommandBuffer, Pacer, task_status_text
from robot_drivers.base import CameraFrame, Driver, DriverError, RobotState, SimulatedDriver
from vla_contracts.poses import Pose

DIAG_PERIOD_S = 1.0  # unchanged diagnostics are re-sent at most this often (wall s)
TASK_REPEAT_TICKS = 30  # an unchanged /task/status is re-sent every this many ticks
WAIT_WINDOW = 1000  # lock-step: the last this many gate waits give the wait percentiles


class DriverLoop:
    """One connected driver, its command buffer, the stack clock and the tick thread.

    Args:
        driver: a connected backend.
        cfg: the stack configuration (``chunk`` and ``driver`` sections).
        publish: called on the tick thread, with the driver lock held, with the measured
            state and its stack-clock stamp (s) once per tick.
        ros_time: the node's ROS time (s); the stack clock of hardware backends.
        on_failure: called on the tick thread with the reason when the driver raised
            :class:`DriverError` and the loop stopped ticking.
        commanders: lock-step: whether some process publishes every arm's commands now (the
            node asks the ROS graph); a tick with none steps without waiting and counts as
            ``lockstep_idle``, not as a timeout. None: always wait.
    """

    def __init__(self, driver: Driver, cfg: StackConfig,
                 publish: Callable[[RobotState, float], None], ros_time: Callable[[], float],
                 on_failure: Callable[[str], None],
                 commanders: Callable[[], bool] | None = None) -> None:
        self.driver = driver
        self.backend = cfg.driver.backend
        self.arms = tuple(cfg.chunk.arms)
        self.simulated = isinstance(driver, SimulatedDriver)
        self.lockstep = self.simulated and cfg.driver.mujoco.clock == "lockstep"
        self.period = driver.control_period if self.simulated else 1.0 / cfg.chunk.rate_hz
        self.lockstep_wait_s = cfg.driver.lockstep_wait_s
        self.buffer = CommandBuffer(self.arms, cfg.driver.command_timeout_s, self.lockstep)
        self.pacer = Pacer(cfg.driver.real_time_factor if self.lockstep else 0.0)
        self._publish = publish
        self._ros_time = ros_time
        self._on_failure = on_failure
        self.lock = threading.RLock()  # driver + buffer
        self._cv = threading.Condition()
        self._stop = threading.Event()
        self.holding = ""
        self.rejected = 0
        self.gate_released = 0  # lock-step ticks whose command arrived in time
        self.gate_timeouts = 0  # lock-step ticks stepped after lockstep_wait_s without one
        self.gate_idle = 0  # lock-step ticks stepped at once: no process publishes commands
        self._commanders = commanders
        self._waits: deque[float] = deque(maxlen=WAIT_WINDOW)  # publish -> release, wall s
        self._late_tick: tuple[float, float] | None = None  # (stamp, publish wall s) timed out
        self._unanswered = False  # the last tick timed out and no command arrived since
        self.late_s: deque[float] = deque(maxlen=WAIT_WINDOW)  # publish -> late command, wall s
        self._last_diag: tuple = ()
        self._last_diag_wall = 0.0
        self._last_task = ""
        self._frame_stamps: dict[str, float] = {}
        self._offset = 0.0  # stack time of the current episode's sim time 0 (s)
        self._last_stack = 0.0
        self._recovered_at = -math.inf  # stack time (s) of the last recover()
        self._thread = threading.Thread(target=self.run, name="driver_tick", daemon=True)

    # ------------------------------------------------------------------ commands in
    def put_pose(self, arm: str, pose: Pose, stamp_s: float) -> bool:
        """Store an EE command (stack-clock stamp, s) and wake the lock-step gate. A command
        stamped at or before the last :meth:`recover` is dropped (the executor planned it on
        the pose it held before the fault; it re-anchors on the measured pose): returns False."""
        now = time.monotonic()
        with self.lock:
            if stamp_s <= self._recovered_at:
                return False
            self.buffer.put_pose(arm, pose, stamp_s, now)
            self._unanswered = False
            late = self._late_tick
            if late is not None and abs(stamp_s - late[0]) < 1e-6:  # the timed-out tick's
                self.late_s.append(now - late[1])
                self._late_tick = None
        with self._cv:
            self._cv.notify_all()
        return True

    def put_gripper(self, arm: str, value: float) -> None:
        """Store a gripper command (0 open .. 1 closed) and wake the lock-step gate."""
        with self.lock:
            self.buffer.put_gripper(arm, value)
        with self._cv:
            self._cv.notify_all()

    def count_rejected(self) -> None:
        """One more malformed command was refused (reported as ``rejected_commands``)."""
        self.rejected += 1

    def reset_episode(self) -> str:
        """New episode of a simulated driver; the stack clock stays monotonic. Returns the
        episode's instruction."""
        with self.lock:
            # the stack clock stays monotonic: the new episode starts one period after the last
            self._offset = self._last_stack + self.period
            text = self.driver.reset_episode()
            self.buffer.clear()
            self._frame_stamps.clear()
        return text

    def recover(self) -> float:
        """Clear the driver's fault and forget buffered commands; commands stamped up to now
        are dropped from here on (see :meth:`put_pose`). Returns the recovery's stack-clock
        time (s), which the node announces on ``/driver/recovered``.

        Raises:
            DriverError: the backend could not recover (the fault stays).
        """
        with self.lock:
            self.driver.recover()
            self.buffer.clear()
            self._recovered_at = max(self._last_stack, self.stack_time())
            return self._recovered_at

    # ------------------------------------------------------------------ what to publish
    def stack_time(self) -> float:
        """Stack clock (s): episode offset + sim time for simulated drivers, else ROS time."""
        if self.simulated:
            return self._offset + self.driver.sim_time
        return self._ros_time()

    def new_frames(self, names: Collection[str], stamp_s: float
                   ) -> list[tuple[str, CameraFrame, float]]:
        """(camera, frame, stack-clock stamp s) of every camera in ``names`` whose frame was
        not published yet; the stamp is the frame's
        sim stamp + episode offset for simulated drivers, else the tick's ``stamp_s``."""
        out = []
        for name, frame in self.driver.read_cameras().items():
            if name in names and self._frame_stamps.get(name) != frame.stamp:
                self._frame_stamps[name] = frame.stamp
                out.append((name, frame, frame.stamp + self._offset if self.simulated else stamp_s))
        return out

    def object_poses(self) -> dict[str, Pose]:
        """Scene objects' poses in the first arm's base frame (privileged simulator state;
        empty for a backend that has none, e.g. real hardware)."""
        poses = getattr(self.driver, "object_poses", None)
        base = getattr(self.driver, "base_position", None)
        if not self.simulated or poses is None or base is None:
            return {}
        origin = base(self.arms[0])
        return {k: Pose(p.position - origin, p.quat_xyzw) for k, p in poses().items()}

    def task_text(self, stamp_s: float) -> str | None:
        """The ``/task/status`` text when it changed or is due again, else None."""
        st = self.driver.task_status()
        text = task_status_text(st.stages_done, st.n_stages, st.success)
        if text != self._last_task or int(stamp_s / self.period) % TASK_REPEAT_TICKS == 0:
            self._last_task = text
            return text
        return None

    def diagnostics(self, force: bool = False) -> tuple[str, str, dict[str, str]] | None:
        """(level, message, values) of the driver status when it changed, every
        ``DIAG_PERIOD_S`` otherwise, or always with ``force``; None when not due."""
        fault = self.driver.fault
        key = (fault, self.holding, self.rejected)
        now = time.monotonic()
        if not force and key == self._last_diag and now - self._last_diag_wall < DIAG_PERIOD_S:
            return None
        self._last_diag, self._last_diag_wall = key, now
        if fault is not None:
            level, message = "error", f"fault {fault.code}: {fault.reason}"
        elif self.holding:
            level, message = "warn", self.holding
        else:
            level, message = "ok", "ok"
        values = {"backend": self.backend, "fault_code": fault.code if fault else "",
                  "holding": self.holding, "rejected_commands": str(self.rejected),
                  "lockstep_released": str(self.gate_released),
                  "lockstep_timeouts": str(self.gate_timeouts),
                  "lockstep_idle": str(self.gate_idle),
                  "lockstep_wait_ms": _ms_summary(self._waits)}
        with self.lock:  # late_s grows on the subscription thread
            values["lockstep_late_ms"] = _ms_summary(self.late_s)
        return level, message, values

    # ------------------------------------------------------------------ tick loop
    def start(self) -> None:
        """Start the tick thread."""
        self._thread.start()

    def _apply(self, state: RobotState, sim_now: float) -> None:
        decision = self.buffer.decide(state, sim_now, time.monotonic())
        self.holding = decision.reason
        if decision.targets:
            self.driver.command(decision.targets)

    def run(self) -> None:
        """The tick thread's body: tick until :meth:`close`, then close the driver."""
        try:
            self._ticks()
        except DriverError as exc:  # the driver cannot be commanded any more: stop ticking
            self.holding = f"driver failed, node stopped ticking: {exc}"
            self._on_failure(self.holding)
        finally:
            # close on the tick thread: the renderer's GL context belongs to this thread
            with self.lock:
                self.driver.close()

    def _engaged(self, sim_now: float) -> bool:
        """Lock-step: is there a commander to wait for at ``sim_now``? Yes when the ROS graph
        shows one (``commanders``), or when the previous tick was commanded (the graph can
        learn of a publisher after its first messages arrive)."""
        if self._commanders is None or self._commanders():
            return True
        with self.lock:
            return self.buffer.newest_stamp() >= sim_now - 1.5 * self.period

    def _gate(self, sim_now: float) -> None:
        """Lock-step: wait (at most ``lockstep_wait_s``) for every arm's command stamped
        ``sim_now``, and count the outcome. A tick nobody was going to answer is ``idle``, not
        a timeout: no commander in the graph (stepped at once), no command since the start,
        an episode reset or a recovery (the executor re-anchors on a fresh pose first), or the
        commander left during the wait or before it commanded again (the last tick of an
        executor that was stopping: it stops spinning before its publishers leave the graph)."""
        t_pub = time.monotonic()
        if not self._engaged(sim_now):
            with self.lock:
                if self._unanswered:  # that timeout was the commander leaving
                    self.gate_timeouts -= 1
                    self.gate_idle += 1
                    self._unanswered = False
                self.gate_idle += 1
            return
        with self._cv:
            ready = self._cv.wait_for(
                lambda: self._stop.is_set() or self.buffer.ready_for(sim_now),
                timeout=self.lockstep_wait_s)
        if ready:
            self.gate_released += 1
            self._waits.append(time.monotonic() - t_pub)
            return
        with self.lock:
            never = self.buffer.newest_stamp() == -math.inf
            if never or not self._engaged(sim_now):
                self.gate_idle += 1
            else:
                self.gate_timeouts += 1
                self._late_tick = (sim_now, t_pub)
                self._unanswered = True

    def _ticks(self) -> None:
        anchor_sim, anchor_wall = None, 0.0
        next_tick = time.monotonic()
        while not self._stop.is_set():
            with self.lock:
                state = self.driver.read_state()
                sim_now = self.stack_time()
                self._last_stack = sim_now
                self._publish(state, sim_now)
            if not self.simulated:
                with self.lock:
                    self._apply(state, sim_now)
                next_tick += self.period
                now = time.monotonic()
                if next_tick < now:  # overran: skip missed ticks instead of spinning to catch up
                    next_tick = now + self.period
                self._stop.wait(next_tick - now)
                continue
            if anchor_sim is None:
                anchor_sim, anchor_wall = sim_now, time.monotonic()
            if self.lockstep:
                self._gate(sim_now)
            with self.lock:
                if self.stack_time() != sim_now:  # reset_episode ran meanwhile
                    continue
                self._apply(state, sim_now)
            delay = self.pacer.delay(sim_now + self.period - anchor_sim,
                                     time.monotonic() - anchor_wall)
            if delay > 0:
                self._stop.wait(delay)
            with self.lock:
                if self.stack_time() == sim_now:
                    self.driver.step()

    def close(self) -> None:
        """Stop the tick thread (which releases the driver); idempotent.

        Raises:
            RuntimeError: the thread did not stop within 5 s.
        """
        self._stop.set()
        with self._cv:
            self._cv.notify_all()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout=5.0)
        if self._thread.is_alive():
            raise RuntimeError("driver_node: tick thread did not stop within 5 s")


def _ms_summary(seconds: deque[float]) -> str:
    """``"p50/p99/max"`` of wall seconds as ms (one decimal); "" when empty."""
    if not seconds:
        return ""
    ms = np.array(seconds) * 1e3
    return "/".join(f"{v:.1f}" for v in (np.percentile(ms, 50), np.percentile(ms, 99), ms.max()))

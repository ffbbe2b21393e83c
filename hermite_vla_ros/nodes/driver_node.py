"""driver_node: a thin ROS shell over any ``Driver`` backend (``driver.backend``).

Publishes ``/joint_states``, ``/<arm>/ee_pose``, ``/<arm>/gripper_state``,
``/camera/<name>/image_raw`` (rgb8, when the driver has a new frame), ``/task/status`` and
``/clock`` (simulated backends), ``/diagnostics`` (faults, holding); subscribes
``/<arm>/ee_command`` (PoseStamped) and ``/<arm>/gripper_command`` (Float64); services
``/driver/reset_episode`` and ``/driver/recover`` (std_srvs/Trigger). Parameters are the
platform YAML's flat ``ros__parameters`` (``--params-file config/<platform>.yaml``).

Clocking: the stack clock of a simulated backend is its sim time plus an episode offset, so
``/clock`` never runs backwards across ``/driver/reset_episode`` (each episode starts one
control period after the last tick of the previous one); every stamp the node publishes is
on that clock. With ``driver.mujoco.clock: lockstep`` the node publishes ``/clock`` and the
state, waits until the executor's command stamped at that sim time arrived for every arm (or
``driver.lockstep_wait_s`` passed), applies it and steps one control period, at most
``driver.real_time_factor`` x real time. With ``clock: realtime`` the driver paces itself
and the node steps without waiting. Hardware backends tick on the wall clock at
``chunk.rate_hz``. A command older than ``driver.command_timeout_s`` makes the arm hold its
measured position (CommandBuffer).
"""
from __future__ import annotations

import sys
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Image, JointState
from std_msgs.msg import Float64, String
from std_srvs.srv import Trigger

from vla_contracts import topics as T
from hermite_vla_ros.nodes.node_main import run_node
from hermite_vla_ros.config import ConfigError, from_ros_parameters
from hermite_vla_ros.driver.tick import CommandBuffer, Pacer, task_status_text
from hermite_vla_ros.messages import msg_to_pose, pose_to_msg, to_stamp
from robot_drivers.base import Driver, DriverError, RobotState, SimulatedDriver
from robot_drivers.registry import create_driver, known_backends

_LEVEL = {"ok": DiagnosticStatus.OK, "warn": DiagnosticStatus.WARN, "error": DiagnosticStatus.ERROR}


def make_driver(node: Node, cfg) -> Driver:
    """The configured backend; ``ros2_control`` is built on this node (it speaks ROS)."""
    if cfg.driver.backend == "ros2_control":
        from hermite_vla_ros.driver.ros2_control_bridge import Ros2ControlBridge

        return Ros2ControlBridge(node=node, config=cfg.driver, arms=tuple(cfg.chunk.arms))
    if cfg.driver.backend not in known_backends():
        raise DriverError(f"unknown driver backend {cfg.driver.backend!r}; known backends: "
                          f"{sorted([*known_backends(), 'ros2_control'])}")
    return create_driver(cfg.driver, tuple(cfg.chunk.arms))


class DriverNode(Node):
    """One driver, its publishers, command subscriptions, services and the tick thread."""

    def __init__(self, **kwargs) -> None:
        super().__init__("driver_node", automatically_declare_parameters_from_overrides=True,
                         **kwargs)
        flat = {k: p.value for k, p in self._parameters.items()}
        self.cfg = cfg = from_ros_parameters(flat, "driver_node parameters")
        self.arms = tuple(cfg.chunk.arms)
        self.frame_id = cfg.chunk.frame_id
        self.driver = make_driver(self, cfg)
        self.driver.connect()
        self.simulated = isinstance(self.driver, SimulatedDriver)
        self.lockstep = self.simulated and cfg.driver.mujoco.clock == "lockstep"
        self.period = self.driver.control_period if self.simulated else 1.0 / cfg.chunk.rate_hz
        self.buffer = CommandBuffer(self.arms, cfg.driver.command_timeout_s, self.lockstep)
        self.pacer = Pacer(cfg.driver.real_time_factor if self.lockstep else 0.0)
        self._lock = threading.RLock()  # driver + buffer
        self._cv = threading.Condition()
        self._stop = threading.Event()
        self._holding = ""
        self._rejected = 0
        self.gate_released = 0  # lock-step ticks whose command arrived in time
        self.gate_timeouts = 0  # lock-step ticks stepped after lockstep_wait_s without one
        self._last_diag: tuple = ()
        self._last_diag_wall = 0.0
        self._last_task = ""
        self._frame_stamps: dict[str, float] = {}
        self._offset = 0.0  # stack time of the current episode's sim time 0 (s)
        self._last_stack = 0.0
        self._make_io()
        self._thread = threading.Thread(target=self._loop, name="driver_tick", daemon=True)
        self._thread.start()
        self.get_logger().info(
            f"driver_node: backend {cfg.driver.backend!r}, arms {list(self.arms)}, "
            f"{'lock-step' if self.lockstep else 'real-time'} at {1.0 / self.period:g} Hz")

    # ------------------------------------------------------------------ I/O
    def _make_io(self) -> None:
        echo_joints = getattr(self.driver, "joint_states_topic", None) == T.JOINT_STATES
        pub = self.create_publisher
        self._pub_joints = None if echo_joints else pub(JointState, T.JOINT_STATES, T.PUBLISH_DEPTH)
        self._pub_pose = {a: pub(PoseStamped, T.ee_pose(a), T.PUBLISH_DEPTH) for a in self.arms}
        self._pub_grip = {a: pub(Float64, T.gripper_state(a), T.PUBLISH_DEPTH) for a in self.arms}
        self._pub_cam = {c: self.create_publisher(Image, T.camera_image(c), T.IMAGE_PUBLISH_DEPTH)
                         for c in self.driver.camera_names()}
        self._pub_diag = self.create_publisher(DiagnosticArray, T.DIAGNOSTICS, T.PUBLISH_DEPTH)
        self._pub_clock = self.create_publisher(Clock, T.CLOCK, T.PUBLISH_DEPTH) if self.simulated else None
        self._pub_task = pub(String, T.TASK_STATUS, T.PUBLISH_DEPTH) if self.simulated else None
        for arm in self.arms:
            self.create_subscription(PoseStamped, T.ee_command(arm),
                                     lambda m, a=arm: self._on_pose(a, m), 10)
            self.create_subscription(Float64, T.gripper_command(arm),
                                     lambda m, a=arm: self._on_gripper(a, m), 10)
        self.create_service(Trigger, T.DRIVER_RESET, self._on_reset)
        self.create_service(Trigger, T.DRIVER_RECOVER, self._on_recover)

    def _on_pose(self, arm: str, msg: PoseStamped) -> None:
        if msg.header.frame_id not in ("", self.frame_id):
            self._reject(f"{T.ee_command(arm)}: frame_id {msg.header.frame_id!r}, expected "
                         f"{self.frame_id!r} (chunk.frame_id) or empty")
            return
        try:
            pose, stamp = msg_to_pose(msg)
        except ValueError as exc:
            self._reject(f"{T.ee_command(arm)}: {exc}")
            return
        with self._lock:
            self.buffer.put_pose(arm, pose, stamp, time.monotonic())
        with self._cv:
            self._cv.notify_all()

    def _on_gripper(self, arm: str, msg: Float64) -> None:
        if not 0.0 <= msg.data <= 1.0:
            self._reject(f"{T.gripper_command(arm)}: {msg.data} is outside [0, 1] "
                         "(0 open, 1 closed)")
            return
        with self._lock:
            self.buffer.put_gripper(arm, msg.data)
        with self._cv:
            self._cv.notify_all()

    def _reject(self, why: str) -> None:
        self._rejected += 1
        self.get_logger().warning(f"rejected command: {why}", throttle_duration_sec=1.0)

    def _on_reset(self, _req, resp):
        if not self.simulated:
            resp.success = False
            resp.message = (f"backend {self.cfg.driver.backend!r} is real hardware: no episode to "
                            "reset (reset_episode needs a simulated backend such as 'mujoco')")
            return resp
        with self._lock:
            # the stack clock stays monotonic: the new episode starts one period after the last
            self._offset = self._last_stack + self.period
            resp.message = self.driver.reset_episode()
            self.buffer.clear()
            self._frame_stamps.clear()
        resp.success = True
        self.get_logger().info(f"new episode: {resp.message!r}")
        return resp

    def _on_recover(self, _req, resp):
        with self._lock:
            try:
                self.driver.recover()
            except DriverError as exc:
                resp.success, resp.message = False, str(exc)
                return resp
            self.buffer.clear()
        resp.success, resp.message = True, "recovered"
        return resp

    # ------------------------------------------------------------------ publishing
    def _publish(self, state: RobotState, stamp_s: float) -> None:
        stamp = to_stamp(stamp_s)
        if self._pub_clock is not None:
            self._pub_clock.publish(Clock(clock=stamp))
        if self._pub_joints is not None:
            js = JointState()
            js.header.stamp = stamp
            for arm in self.arms:
                a = state.arms[arm]
                js.name.extend(a.joint_names)
                js.position.extend(float(v) for v in a.joint_positions)
                js.velocity.extend(float(v) for v in a.joint_velocities)
            self._pub_joints.publish(js)
        for arm in self.arms:
            a = state.arms[arm]
            self._pub_pose[arm].publish(pose_to_msg(a.ee_pose, stamp_s, self.frame_id))
            self._pub_grip[arm].publish(Float64(data=float(a.gripper)))
        for name, frame in self.driver.read_cameras().items():
            if name in self._pub_cam and self._frame_stamps.get(name) != frame.stamp:
                self._frame_stamps[name] = frame.stamp
                frame_stamp = frame.stamp + self._offset if self.simulated else stamp_s
                h, w = frame.rgb.shape[:2]
                img = Image(height=h, width=w, encoding="rgb8", is_bigendian=0, step=3 * w)
                img.header.stamp, img.header.frame_id = to_stamp(frame_stamp), name
                img.data = frame.rgb.tobytes()
                self._pub_cam[name].publish(img)
        if self._pub_task is not None:
            st = self.driver.task_status()
            text = task_status_text(st.stages_done, st.n_stages, st.success)
            if text != self._last_task or int(stamp_s / self.period) % 30 == 0:
                self._last_task = text
                self._pub_task.publish(String(data=text))
        self._publish_diag(stamp)

    def _publish_diag(self, stamp) -> None:
        fault = self.driver.fault
        key = (fault, self._holding, self._rejected)
        now = time.monotonic()
        if key == self._last_diag and now - self._last_diag_wall < 1.0:
            return
        self._last_diag, self._last_diag_wall = key, now
        if fault is not None:
            level, message = "error", f"fault {fault.code}: {fault.reason}"
        elif self._holding:
            level, message = "warn", self._holding
        else:
            level, message = "ok", "ok"
        values = {"backend": self.cfg.driver.backend, "fault_code": fault.code if fault else "",
                  "holding": self._holding, "rejected_commands": str(self._rejected),
                  "lockstep_released": str(self.gate_released),
                  "lockstep_timeouts": str(self.gate_timeouts)}
        status = DiagnosticStatus(level=_LEVEL[level], name="driver_node", message=message,
                                  hardware_id=self.cfg.driver.backend,
                                  values=[KeyValue(key=k, value=v) for k, v in values.items()])
        arr = DiagnosticArray(status=[status])
        arr.header.stamp = stamp
        self._pub_diag.publish(arr)

    # ------------------------------------------------------------------ tick loop
    def _stack_time(self) -> float:
        """Stack clock (s): episode offset + sim time for simulated drivers, else ROS time."""
        if self.simulated:
            return self._offset + self.driver.sim_time
        return self.get_clock().now().nanoseconds * 1e-9

    def _apply(self, state: RobotState, sim_now: float) -> None:
        decision = self.buffer.decide(state, sim_now, time.monotonic())
        self._holding = decision.reason
        if decision.targets:
            self.driver.command(decision.targets)

    def _loop(self) -> None:
        try:
            self._ticks()
        except DriverError as exc:  # the driver cannot be commanded any more: stop ticking
            self._holding = f"driver failed, node stopped ticking: {exc}"
            self.get_logger().error(self._holding)
            self._last_diag = ()
            self._publish_diag(self.get_clock().now().to_msg())
        finally:
            # close on the tick thread: the renderer's GL context belongs to this thread
            with self._lock:
                self.driver.close()

    def _ticks(self) -> None:
        anchor_sim, anchor_wall = None, 0.0
        next_tick = time.monotonic()
        while not self._stop.is_set():
            with self._lock:
                state = self.driver.read_state()
                sim_now = self._stack_time()
                self._last_stack = sim_now
                self._publish(state, sim_now)
            if not self.simulated:
                with self._lock:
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
                with self._cv:
                    ready = self._cv.wait_for(
                        lambda: self._stop.is_set() or self.buffer.ready_for(sim_now),
                        timeout=self.cfg.driver.lockstep_wait_s)
                if ready:
                    self.gate_released += 1
                else:
                    self.gate_timeouts += 1
            with self._lock:
                if self._stack_time() != sim_now:  # reset_episode ran meanwhile
                    continue
                self._apply(state, sim_now)
            delay = self.pacer.delay(sim_now + self.period - anchor_sim,
                                     time.monotonic() - anchor_wall)
            if delay > 0:
                self._stop.wait(delay)
            with self._lock:
                if self._stack_time() == sim_now:
                    self.driver.step()

    def close(self) -> None:
        """Stop the tick thread and release the driver (idempotent)."""
        self._stop.set()
        with self._cv:
            self._cv.notify_all()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout=5.0)
        if self._thread.is_alive():
            raise RuntimeError("driver_node: tick thread did not stop within 5 s")


def main(args: list[str] | None = None) -> int:
    # bad config or an unreachable arm: say which, exit 1
    return run_node(DriverNode, args, name="driver_node", fatal=(DriverError, ConfigError),
                    finish=lambda node: node.close())


if __name__ == "__main__":
    sys.exit(main())

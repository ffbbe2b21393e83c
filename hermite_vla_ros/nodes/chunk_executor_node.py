"""``chunk_executor_node``: chunks in, one absolute EE command per control tick out.

Thin shell over :class:`hermite_vla_ros.executor.core.ChunkExecutor` (all scheduling,
alignment, blending, limits and the watchdog live there):

- subscribes ``/action_chunk`` (JointTrajectory; a malformed message is rejected with a
  logged, counted reason ``malformed_msg``), ``/<arm>/ee_pose`` and ``/<arm>/gripper_state``
  (all three are read by the ticks, not through executor callbacks: the newest pose and
  gripper state (every ``INPUTS_EVERY_S`` once anchored), every chunk
  (:mod:`hermite_vla_ros.nodes.polled_inputs`, :mod:`hermite_vla_ros.nodes.chunk_intake`);
  they are read from their serialized bytes and
  the commands written as bytes, :mod:`hermite_vla_ros.messages_cdr`: this keeps a 1 kHz
  tick's period free of rclpy's per-message cost);
- on a timer at ``executor.control_rate_hz`` (0 = the chunk rate) on the node clock (sim time
  under ``use_sim_time``) publishes ``/<arm>/ee_command`` (PoseStamped) and
  ``/<arm>/gripper_command`` (Float64), ``/executor/seam`` (Header, stamp = the first tick
  from a new chunk), ``/executor/chunk_request`` (Header, stamp = now) when the core asks,
  and ``/diagnostics`` every ``executor.diagnostics_period_s`` (once the tick's command is
  out);
- services ``/executor/start``, ``/executor/stop``, ``/executor/reset``, ``/executor/suspend``
  and ``/executor/home`` (std_srvs/Trigger);
- ``ros2 param set`` of ``executor.blend``, ``blend_steps``, ``blend_profile``,
  ``ensemble_decay``, ``blend_from`` at run time (the parameters the schema marks changeable,
  :mod:`hermite_vla_ros.node_params`; validated; they apply from the next handover and show in
  ``/diagnostics`` key ``blend``); every other parameter is read-only (``ros2 param describe``).

Nothing is commanded before a measured pose of every arm has been seen: the core is reset
onto the first complete set of measured poses (and started then when ``executor.autostart``).
Those first poses and grippers are the *home* of the node. ``reset`` drops everything, commands
nothing, forgets the poses and grippers it had and re-anchors on the first measured poses
stamped strictly after the call (and, for arms that publish a gripper state, a gripper state
received after it), so a simulated driver's episode reset (a teleport) is picked up with no
command step: the first command after ``reset`` is the new measured pose (clamped into the
executor's workspace box, inside the driver's, where a hold outside it would latch the driver's
fault). ``suspend`` drops
everything and commands nothing until the next ``reset`` (the runner suspends the executor
across a driver's teleport, so no command of the old episode reaches the new one). ``home``
moves from the current command to the home poses on a jerk-limited trajectory within the stop
limits (:meth:`ChunkExecutor.move_to`; state ``moving``, then ``holding``) and answers
``"moving home: duration_s=<s>"`` (:func:`hermite_vla_ros.stack.episode.home_reply`); it
fails, naming why, before any pose was seen or while the executor waits for poses after
``reset``. ``start`` before any pose is remembered and applied once the poses arrive. While the
driver reports a fault on ``/diagnostics`` (``fault_code``) nothing is commanded; once it clears
(``/driver/recover``) the executor re-anchors like ``reset`` does and a started executor starts
again on the measured pose.

Parameters: the platform YAML (``--ros-args --params-file config/<platform>.yaml``); the node
declares ``chunk.*`` and ``executor.*`` with their descriptors (nodes/param_descriptors.py).
"""
from __future__ import annotations

import dataclasses
import math
import sys

import numpy as np

from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import SetParametersResult
from geometry_msgs.msg import PoseStamped
from rclpy.clock import JumpThreshold
from rclpy.duration import Duration
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.node import Node
from rclpy.qos import QoSProfile
from std_msgs.msg import Float64, Header
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from vla_contracts import topics as T
from hermite_vla_ros.nodes.node_main import run_node
from hermite_vla_ros.nodes.paced_gc import PacedCollector
from hermite_vla_ros.nodes.realtime import set_thread_priority
from hermite_vla_ros.nodes.runtime_params import apply_runtime_parameters
from hermite_vla_ros.nodes.chunk_intake import ChunkIntake
from hermite_vla_ros.nodes.polled_inputs import (
    INPUTS_EVERY_S, MeasuredInputs, PolledGroup, driver_fault_codes)
from hermite_vla_ros.config import StackConfig
from hermite_vla_ros.node_params import NODE_SCHEMAS
from hermite_vla_ros.nodes.param_descriptors import declare_node_parameters
from hermite_vla_ros.executor.core import ChunkExecutor
from hermite_vla_ros.messages import diagnostics_msg, to_stamp
from hermite_vla_ros.messages_cdr import PoseStampedWriter, float64_bytes
from hermite_vla_ros.stack.episode import home_reply
from vla_contracts.poses import Pose


class ChunkExecutorNode(Node):
    """ROS shell of the chunk executor (see module docstring)."""

    def __init__(self, **kwargs) -> None:
        super().__init__("chunk_executor_node", **kwargs)
        self.cfg: StackConfig
        self.cfg, _ = declare_node_parameters(self, NODE_SCHEMAS["chunk_executor_node"])
        self.spec = self.cfg.chunk
        self.core = ChunkExecutor(self.spec, self.cfg.executor)
        self.arms = tuple(self.spec.arms)
        # re-anchor on poses stamped > this (s); None = anchored; inf = suspended
        self._reset_after: float | None = -math.inf
        self.home: tuple[dict[str, Pose], dict[str, float]] | None = None  # first anchor
        self._start_pending = self.cfg.executor.autostart
        self._last_diag = -1e9
        self._diag_due: float | None = None  # the tick time of diagnostics not built yet (s)
        self._diag_msg: DiagnosticArray | None = None  # built, not published yet
        self.ticks = 0
        self.malformed = 0

        # no default QoS event handlers on the publishers: each is a waitable the executor
        # adds to its wait set on every wake (1000 per second at 1 kHz); an incompatible
        # subscriber is still reported on its own side
        quiet = {"event_callbacks": PublisherEventCallbacks(use_default_callbacks=False)}

        def pub(kind, topic):
            return self.create_publisher(kind, topic, T.PUBLISH_DEPTH, **quiet)
        self._pub_cmd = {a: pub(PoseStamped, T.ee_command(a)) for a in self.arms}
        self._pub_grip = {a: pub(Float64, T.gripper_command(a)) for a in self.arms}
        self._pub_seam = pub(Header, T.SEAM)
        self._pub_request = pub(Header, T.CHUNK_REQUEST)
        self._pub_diag = pub(DiagnosticArray, T.DIAGNOSTICS)
        self._cmd_bytes = PoseStampedWriter(self.spec.frame_id)  # commands published as bytes
        self.create_subscription(DiagnosticArray, T.DIAGNOSTICS, self._on_diagnostics_bytes,
                                 50, raw=True)
        self._driver_fault = ""  # the driver's latched fault code ("" = none)
        self._resume_after_fault = False
        # chunks, measured poses and grippers (every driver tick, up to 1 kHz) are read by
        # the control tick itself from their bytes (polled_inputs, chunk_intake; rclpy's
        # deserialization of a chunk alone takes most of a 1 kHz tick), not by callbacks
        polled = PolledGroup()
        self._chunks = ChunkIntake(
            self.create_subscription(JointTrajectory, T.ACTION_CHUNK, lambda raw: None,
                                     QoSProfile(depth=10), raw=True, callback_group=polled),
            self.spec, self.core.control_period, self._on_chunk, self._on_malformed)
        # split (above 400 Hz): garbage collection too is deferred work after a tick (paced_gc)
        self._gc = PacedCollector() if self._chunks.split else None
        self._measured = MeasuredInputs(self, self.arms, polled, self._maybe_reset,
                                        max(1, round(INPUTS_EVERY_S / self.core.control_period)))
        self.create_service(Trigger, T.EXECUTOR_START, self._on_start)
        self.create_service(Trigger, T.EXECUTOR_STOP, self._on_stop)
        self.create_service(Trigger, T.EXECUTOR_RESET, self._on_reset)
        self.create_service(Trigger, T.EXECUTOR_SUSPEND, self._on_suspend)
        self.create_service(Trigger, T.EXECUTOR_HOME, self._on_home)
        self._timer = self.create_timer(self.core.control_period, self._on_tick)
        # a jump of the node clock between ticks (sim /clock going back, or far forward): the
        # core keeps motion time where it is (executor/clock.py); the handle must stay alive
        self._jump_handle = self.get_clock().create_jump_callback(
            JumpThreshold(min_forward=Duration(seconds=self.cfg.executor.max_tick_gap_s),
                          min_backward=Duration(nanoseconds=-1), on_clock_change=False),
            post_callback=self._on_clock_jump)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        refused = set_thread_priority(self.cfg.executor.thread_priority)  # the spinning thread
        if refused:
            self.get_logger().warning(f"executor.thread_priority: {refused}; running on the "
                                      "normal scheduler")
        self.get_logger().info(
            f"chunk executor: blend={self.cfg.executor.blend} arms={list(self.arms)} "
            f"T={self.spec.T} W={self.spec.W} chunk {self.spec.rate_hz:g} Hz, control "
            f"{self.core.control_rate_hz:g} Hz")

    def destroy_node(self) -> None:
        if getattr(self, "_gc", None) is not None:  # (also after a failed __init__)
            self._gc.close()
        super().destroy_node()

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_clock_jump(self, jump) -> None:
        delta = jump.delta.nanoseconds * 1e-9
        self.core.note_clock_jump(delta)
        self.get_logger().warning(
            f"node clock jumped by {delta:+.3f} s: motion continues without a step; chunks "
            "stamped before the jump will be refused", throttle_duration_sec=1.0)

    # ------------------------------------------------------------------ inputs
    def _maybe_reset(self) -> None:
        """Anchor the core on the first complete set of fresh measured poses (every arm's pose
        stamped after the reset; a fresh gripper state of every arm that publishes one)."""
        if self._reset_after is None or len(self._measured.poses) < len(self.arms):
            return
        if any(stamp <= self._reset_after for _, stamp in self._measured.poses.values()):
            return
        if not self._measured.gripper_arms <= set(self._measured.grippers):
            return
        now = self._now()
        # (contact can leave the arm a few mm outside the box: the core holds the nearest pose
        # inside its box, which lies inside the driver's, where a hold outside would latch the
        # driver's workspace fault again)
        poses = {a: p for a, (p, _) in self._measured.poses.items()}
        grippers = {a: self._measured.grippers.get(a, 0.0) for a in self.arms}
        self.core.reset(poses, grippers, now)
        self._reset_after = None
        if self.home is None:
            self.home = (poses, grippers)
        if self._start_pending:
            self.core.start(now)
            self._start_pending = False
        self.get_logger().info(f"holding measured pose; started={self.core.started}")

    def _on_malformed(self, reason: str) -> None:
        """An ``/action_chunk`` message that is no valid chunk (chunk_intake)."""
        self.malformed += 1
        self.core.note_rejection("malformed_msg", reason)
        self.get_logger().warning(f"chunk rejected (malformed_msg): {reason}")

    def _on_chunk(self, chunk: np.ndarray, stamp: float) -> None:
        """A chunk read from ``/action_chunk`` (chunk_intake), stamped ``stamp`` (s)."""
        res = self.core.submit(chunk, stamp, self._now())
        if not res.accepted:
            self.get_logger().warning(f"chunk rejected ({res.reason}): {res.detail}")

    # ------------------------------------------------------------------ control tick
    def _on_tick(self) -> None:
        # every tick while anchoring or blending from the measured pose (the only uses)
        self._measured.read(self._reset_after is not None
                            or self.core.cfg.blend_from == "measured")
        self._chunks.at_tick()
        now = self._now()
        if now <= 0.0:  # sim time not received yet
            return
        poses = self._measured.poses
        measured = {a: p for a, (p, _) in poses.items()} if len(poses) == len(self.arms) else None
        late = self.core.stats.late_ticks
        cmd = self.core.tick(now, measured)
        self.ticks += 1
        if self.core.stats.late_ticks != late:
            self.get_logger().warning(
                f"control tick {self.core.stats.last_late_tick_s * 1e3:.1f} ms after the last "
                f"(over executor.late_tick_factor = {self.cfg.executor.late_tick_factor:g} "
                "periods): the driver held the last command; resending it and resuming from "
                "rest", throttle_duration_sec=1.0)
        if cmd.targets is not None:
            for arm, target in cmd.targets.items():
                pose = target.pose
                self._pub_cmd[arm].publish(self._cmd_bytes.write(pose.position, pose.quat_xyzw,
                                                                 now))
                self._pub_grip[arm].publish(float64_bytes(target.gripper))
        if cmd.is_seam:
            self._pub_seam.publish(Header(stamp=to_stamp(cmd.seam_stamp), frame_id=self.spec.frame_id))
        if cmd.request_chunk:
            self._pub_request.publish(Header(stamp=to_stamp(now), frame_id=self.spec.frame_id))
        if now - self._last_diag >= self.cfg.executor.diagnostics_period_s:
            self._last_diag = self._diag_due = now
        self._after_tick()

    def _after_tick(self) -> None:
        """Once the command is out, the work for later ticks; split (above 400 Hz) one job
        per period, the first of: a chunk's next stage (chunk_intake), the diagnostics' next
        (build, publish), a due garbage collection (paced_gc), the core's (after_tick)."""
        split = self._chunks.split
        if self._chunks.after_tick() and split:
            return
        if self._diag_due is not None:
            self._diag_msg, self._diag_due = self._diagnostics(self._diag_due), None
            if split:
                return
        if self._diag_msg is not None:
            self._pub_diag.publish(self._diag_msg)
            self._diag_msg = None
            if split:
                return
        if self._gc is not None and self._gc.step():
            return
        self.core.after_tick()

    def _diagnostics(self, now: float) -> DiagnosticArray:
        """The ``/diagnostics`` array of the tick at ``now`` (s)."""
        values = self.core.diagnostics()
        values["ticks"] = str(self.ticks)
        values["waiting_for_pose"] = str(self._reset_after is not None).lower()
        values["suspended"] = str(self._reset_after == math.inf).lower()
        level, message = self.core.health()
        return diagnostics_msg("chunk_executor", level, message, ",".join(self.arms), values,
                               to_stamp(now))

    def _on_set_parameters(self, params) -> SetParametersResult:
        """Run-time ``executor.*`` changes (runtime_params; they apply from the next
        handover); anything that shapes the chunk or the control loop is refused."""
        result, changes = apply_runtime_parameters(params, self.core)
        if changes:
            self.cfg = dataclasses.replace(self.cfg, executor=self.core.cfg)
            self.get_logger().info(f"executor reconfigured: {changes}")
        return result

    # ------------------------------------------------------------------ services
    def _on_start(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if self._reset_after is not None:
            self._start_pending = True
            response.success, response.message = True, "will start once a measured pose arrives"
        else:
            self.core.start(self._now())
            response.success, response.message = True, "started"
        return response

    def _on_stop(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self._start_pending = False
        self.core.stop(self._now())
        response.success, response.message = True, f"stopping ({self.core.state})"
        return response

    def _forget(self, reset_after: float) -> None:
        """A fresh idle core (nothing commanded; a chunk still being read is dropped, counted
        ``not_running``); re-anchor on poses stamped > reset_after."""
        self.core = ChunkExecutor(self.spec, self.cfg.executor)
        if self._chunks.drop():
            self.core.note_rejection("not_running", "chunk arrived before a reset / suspend")
        self._measured.poses.clear()
        self._measured.grippers.clear()
        self._reset_after = reset_after
        self._start_pending = False

    def _on_diagnostics_bytes(self, raw: bytes) -> None:
        """Follow the driver's latched fault (``fault_code`` of status ``driver_node`` in a
        serialized ``/diagnostics`` array, polled_inputs.driver_fault_codes): while the arm
        holds in a fault nothing is commanded (as suspended: the plan would run away from the
        held arm); once the fault clears (``/driver/recover``) the executor re-anchors on the
        measured poses stamped after that, and a started executor starts again there, so the
        policy resumes from where the arm is, without a jump."""
        try:
            codes = driver_fault_codes(raw)
        except ValueError as exc:
            self.get_logger().warning(f"/diagnostics ignored: {exc}", throttle_duration_sec=5.0)
            return
        for code in codes:
            if code == self._driver_fault:
                continue
            if code and not self._driver_fault:
                self._resume_after_fault = self._reset_after != math.inf and (
                    self.core.started or self._start_pending)
                self._forget(math.inf)
                self.get_logger().warning(f"driver fault {code!r}: commanding nothing until "
                                          "it is recovered")
            elif not code and self._reset_after == math.inf:
                resume = self._resume_after_fault
                self._forget(self._now())
                self._start_pending = resume
                self.get_logger().warning("driver recovered: re-anchoring on the measured pose "
                                          f"(resume={resume})")
            self._driver_fault = code

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self._forget(self._now())
        response.success = True
        response.message = "reset: holding on the next measured pose"
        return response

    def _on_suspend(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self._forget(math.inf)
        response.success = True
        response.message = "suspended: nothing is commanded until /executor/reset"
        return response

    def _on_home(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        response.success = False
        if self.home is None:
            response.message = (f"no home pose yet: no measured pose of every arm "
                                f"{list(self.arms)} has been seen since start-up (home = the "
                                "first measured poses)")
        elif self._reset_after is not None:
            response.message = ("executor is waiting for measured poses after "
                                f"{T.EXECUTOR_RESET} / {T.EXECUTOR_SUSPEND}; call "
                                f"{T.EXECUTOR_HOME} once it holds a pose")
        else:
            self._start_pending = False
            try:
                duration = self.core.move_to(*self.home, self._now())
            except ValueError as exc:
                response.message = f"cannot move home: {exc}"
            else:
                response.success = True
                response.message = home_reply(duration)
        return response


def main(args: list[str] | None = None) -> int:
    return run_node(ChunkExecutorNode, args, name="chunk_executor_node")


if __name__ == "__main__":
    sys.exit(main())

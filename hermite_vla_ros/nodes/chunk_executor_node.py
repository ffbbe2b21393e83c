"""``chunk_executor_node``: chunks in, one absolute EE command per control tick out.

Thin shell over :class:`hermite_vla_ros.executor.core.ChunkExecutor` (all scheduling,
alignment, blending, limits and the watchdog live there):

- subscribes ``/action_chunk`` (JointTrajectory; a malformed message is rejected with a
  logged, counted reason ``malformed_msg``), ``/<arm>/ee_pose`` and ``/<arm>/gripper_state``;
- on a timer at ``executor.control_rate_hz`` (0 = the chunk rate) on the node clock (sim time
  under ``use_sim_time``) publishes ``/<arm>/ee_command`` (PoseStamped) and
  ``/<arm>/gripper_command`` (Float64), ``/executor/seam`` (Header, stamp = the first tick
  from a new chunk), ``/executor/chunk_request`` (Header, stamp = now) when the core asks,
  and ``/diagnostics`` every ``executor.diagnostics_period_s``;
- services ``/executor/start``, ``/executor/stop``, ``/executor/reset`` (std_srvs/Trigger);
- ``ros2 param set`` of ``executor.blend``, ``blend_steps``, ``ensemble_decay``,
  ``blend_from`` at run time (validated; they apply from the next handover and show in
  ``/diagnostics`` key ``blend``); other sections and keys are refused with the reason.

Nothing is commanded before a measured pose of every arm has been seen: the core is reset
onto the first complete set of measured poses (and started then when ``executor.autostart``).
``reset`` drops everything and re-anchors on the first measured poses stamped at or after the
call (so a driver episode reset is picked up); ``start`` before any pose is remembered and
applied once the poses arrive.

Parameters: the platform YAML (``--ros-args --params-file config/<platform>.yaml``).
"""
from __future__ import annotations

import dataclasses
import sys

from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import SetParametersResult
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from rclpy.qos import QoSProfile, qos_profile_sensor_data
from std_msgs.msg import Float64, Header
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from vla_contracts import topics as T
from hermite_vla_ros.nodes.node_main import run_node
from hermite_vla_ros.config import ConfigError, StackConfig, flat_parameters, from_ros_parameters
from hermite_vla_ros.executor.config import RUNTIME_KEYS
from hermite_vla_ros.executor.core import ChunkExecutor
from hermite_vla_ros.messages import (
    ChunkFormatError, diagnostics_msg, msg_to_chunk, msg_to_pose, pose_to_msg, to_stamp)
from vla_contracts.poses import Pose


class ChunkExecutorNode(Node):
    """ROS shell of the chunk executor (see module docstring)."""

    def __init__(self, **kwargs) -> None:
        super().__init__("chunk_executor_node",
                         automatically_declare_parameters_from_overrides=True, **kwargs)
        flat = {name: self.get_parameter(name).value for name in self._parameters}
        self.cfg: StackConfig = from_ros_parameters(flat, "chunk_executor_node parameters")
        for name, value in flat_parameters(self.cfg).items():  # every effective value visible
            if name.split(".", 1)[0] in ("chunk", "executor") and not self.has_parameter(name):
                self.declare_parameter(name, value)
        self.spec = self.cfg.chunk
        self.core = ChunkExecutor(self.spec, self.cfg.executor)
        self.arms = tuple(self.spec.arms)
        self._poses: dict[str, tuple[Pose, float]] = {}
        self._grippers: dict[str, float] = {}
        self._reset_after: float | None = -1.0  # re-anchor on poses stamped >= this (s)
        self._start_pending = self.cfg.executor.autostart
        self._last_diag = -1e9
        self.ticks = 0
        self.malformed = 0

        self._pub_cmd = {a: self.create_publisher(PoseStamped, T.ee_command(a), T.PUBLISH_DEPTH) for a in self.arms}
        self._pub_grip = {a: self.create_publisher(Float64, T.gripper_command(a), T.PUBLISH_DEPTH) for a in self.arms}
        self._pub_seam = self.create_publisher(Header, T.SEAM, T.PUBLISH_DEPTH)
        self._pub_request = self.create_publisher(Header, T.CHUNK_REQUEST, T.PUBLISH_DEPTH)
        self._pub_diag = self.create_publisher(DiagnosticArray, T.DIAGNOSTICS, T.PUBLISH_DEPTH)
        self.create_subscription(JointTrajectory, T.ACTION_CHUNK, self._on_chunk, QoSProfile(depth=10))
        for arm in self.arms:
            self.create_subscription(PoseStamped, T.ee_pose(arm), self._pose_cb(arm),
                                     qos_profile_sensor_data)
            self.create_subscription(Float64, T.gripper_state(arm), self._gripper_cb(arm),
                                     qos_profile_sensor_data)
        self.create_service(Trigger, T.EXECUTOR_START, self._on_start)
        self.create_service(Trigger, T.EXECUTOR_STOP, self._on_stop)
        self.create_service(Trigger, T.EXECUTOR_RESET, self._on_reset)
        self._timer = self.create_timer(self.core.control_period, self._on_tick)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.get_logger().info(
            f"chunk executor: blend={self.cfg.executor.blend} arms={list(self.arms)} "
            f"T={self.spec.T} W={self.spec.W} chunk {self.spec.rate_hz:g} Hz, control "
            f"{self.core.control_rate_hz:g} Hz")

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    # ------------------------------------------------------------------ inputs
    def _pose_cb(self, arm: str):
        def cb(msg: PoseStamped) -> None:
            try:
                pose, stamp = msg_to_pose(msg)
            except ValueError as exc:
                self.get_logger().warning(f"{arm} ee_pose ignored: {exc}",
                                          throttle_duration_sec=5.0)
                return
            self._poses[arm] = (pose, stamp)
            self._maybe_reset()
        return cb

    def _gripper_cb(self, arm: str):
        def cb(msg: Float64) -> None:
            self._grippers[arm] = float(msg.data)
        return cb

    def _maybe_reset(self) -> None:
        """Anchor the core on the first complete set of fresh measured poses."""
        if self._reset_after is None or len(self._poses) < len(self.arms):
            return
        if any(stamp < self._reset_after for _, stamp in self._poses.values()):
            return
        now = self._now()
        self.core.reset({a: p for a, (p, _) in self._poses.items()},
                        {a: self._grippers.get(a, 0.0) for a in self.arms}, now)
        self._reset_after = None
        if self._start_pending:
            self.core.start(now)
            self._start_pending = False
        self.get_logger().info(f"holding measured pose; started={self.core.started}")

    def _on_chunk(self, msg: JointTrajectory) -> None:
        now = self._now()
        try:
            chunk, stamp = msg_to_chunk(msg, self.spec)
        except ChunkFormatError as exc:
            self.malformed += 1
            self.core.note_rejection("malformed_msg", str(exc))
            self.get_logger().warning(f"chunk rejected (malformed_msg): {exc}")
            return
        res = self.core.submit(chunk, stamp, now)
        if not res.accepted:
            self.get_logger().warning(f"chunk rejected ({res.reason}): {res.detail}")

    # ------------------------------------------------------------------ control tick
    def _on_tick(self) -> None:
        now = self._now()
        if now <= 0.0:  # sim time not received yet
            return
        measured = {a: p for a, (p, _) in self._poses.items()} if len(self._poses) == len(self.arms) else None
        cmd = self.core.tick(now, measured)
        self.ticks += 1
        if cmd.targets is not None:
            for arm, target in cmd.targets.items():
                self._pub_cmd[arm].publish(pose_to_msg(target.pose, now, self.spec.frame_id))
                self._pub_grip[arm].publish(Float64(data=float(target.gripper)))
        if cmd.is_seam:
            self._pub_seam.publish(Header(stamp=to_stamp(cmd.seam_stamp), frame_id=self.spec.frame_id))
        if cmd.request_chunk:
            self._pub_request.publish(Header(stamp=to_stamp(now), frame_id=self.spec.frame_id))
        if now - self._last_diag >= self.cfg.executor.diagnostics_period_s:
            self._last_diag = now
            self._publish_diagnostics(now)

    def _publish_diagnostics(self, now: float) -> None:
        values = self.core.diagnostics()
        values["ticks"] = str(self.ticks)
        values["waiting_for_pose"] = str(self._reset_after is not None).lower()
        level = "ok"
        if values["state"] == "stopping" or self.core.stats.watchdog_stops:
            level = "warn"
        self._pub_diag.publish(diagnostics_msg("chunk_executor", level, values["state"],
                                               ",".join(self.arms), values, to_stamp(now)))

    def _on_set_parameters(self, params) -> SetParametersResult:
        """Run-time ``executor.*`` changes (seam strategy and its settings; they apply from
        the next handover); anything that shapes the chunk or the control loop is refused."""
        changes, fixed = {}, []
        for p in params:
            section, _, key = p.name.partition(".")
            if section == "executor":
                changes[key] = p.value
            elif section in StackConfig.__dataclass_fields__:
                fixed.append(p.name)
        if fixed:
            return SetParametersResult(successful=False, reason=(
                f"{fixed} cannot change while the node runs (restart it); changeable: "
                f"{['executor.' + k for k in RUNTIME_KEYS]}"))
        if changes:
            try:
                self.core.reconfigure(**changes)
            except ConfigError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
            self.cfg = dataclasses.replace(self.cfg, executor=self.core.cfg)
            self.get_logger().info(f"executor reconfigured: {changes}")
        return SetParametersResult(successful=True)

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

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self.core = ChunkExecutor(self.spec, self.cfg.executor)
        self._reset_after = self._now()
        self._start_pending = False
        response.success = True
        response.message = "reset: holding on the next measured pose"
        return response


def main(args: list[str] | None = None) -> int:
    return run_node(ChunkExecutorNode, args, name="chunk_executor_node")


if __name__ == "__main__":
    sys.exit(main())

"""``policy_node``: observations in, ``/action_chunk`` out, on request of the executor.

Thin shell: subscribes the driver's camera images, ``/<arm>/ee_pose``, ``/<arm>/gripper_state``,
for a ``state``-mode policy the simulated driver's ``/sim/objects/<name>/pose`` (privileged
simulator state), and ``/instruction`` into an :class:`~hermite_vla_ros.policy.observation.ObservationAssembler`; on
each ``/executor/chunk_request`` it assembles the latest observation (rejecting parts older
than ``policy.max_obs_age_s``, reported on ``/diagnostics``) and hands it to an
:class:`~hermite_vla_ros.policy.inference.InferenceWorker` thread, so no ROS callback ever
waits for inference. Each chunk is published with ``header.stamp`` = the observation stamp
(:func:`hermite_vla_ros.messages.chunk_to_msg`), and ``/diagnostics`` gets its timing:
``infer_ms`` (policy call), ``e2e_ms`` (request received -> chunk published, wall clock),
``obs_age_ms`` (node clock). A backend's chunk that is not real and finite (local or remote)
is never published: it is an error on ``/diagnostics`` and counted (``bad_actions``).

Parameters: the platform YAML (``--ros-args --params-file config/<platform>.yaml``).
"""
from __future__ import annotations

import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.clock import JumpThreshold
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import QoSProfile, qos_profile_sensor_data
from sensor_msgs.msg import Image
from std_msgs.msg import Float64, Header, String
from trajectory_msgs.msg import JointTrajectory

from vla_contracts import topics as T
from hermite_vla_ros.nodes.node_main import run_node
from hermite_vla_ros.config import StackConfig
from hermite_vla_ros.node_params import NODE_SCHEMAS
from hermite_vla_ros.nodes.param_descriptors import declare_node_parameters
from hermite_vla_ros.messages import chunk_to_msg, diagnostics_msg, from_stamp, msg_to_pose
from hermite_vla_ros.policy.observation import ObservationAssembler, StaleObservation
from hermite_vla_ros.policy.inference import InferenceRequest, InferenceResult, InferenceWorker
from hermite_vla_ros.policy.backend import create_policy, policy_cameras, policy_objects
from hermite_vla_ros.policy.prefix import make_planner
from hermite_vla_ros.policy.delay import DelayInjector
from policy_server.policy import Policy
from policy_server.models.text_cache import text_encoder_seconds
from vla_contracts.images import image_to_rgb


class PolicyNode(Node):
    """Answers chunk requests with chunks computed off the callback threads."""

    def __init__(self, policy: Policy | None = None, **kwargs) -> None:
        super().__init__("policy_node", **kwargs)
        self.cfg: StackConfig
        self.cfg, _ = declare_node_parameters(self, NODE_SCHEMAS["policy_node"])
        t_policy = time.perf_counter()
        if policy is None:
            policy, self.backend = create_policy(self.cfg)
        else:
            self.backend = f"in-process {type(policy).__name__}"
        self._policy_s = time.perf_counter() - t_policy  # start-up: weights (+ text encoder)
        self.policy = policy
        self.spec = self.cfg.chunk
        cameras = policy_cameras(policy.metadata, self.cfg)
        objects = policy_objects(policy.metadata, self.cfg)
        self.assembler = ObservationAssembler(self.spec.arms, cameras, self.cfg.policy.max_obs_age_s,
                                              self.cfg.policy.default_instruction, objects)
        self.rtc, rtc_note = make_planner(self.cfg, policy.metadata)  # real-time chunking
        if rtc_note:
            self.get_logger().info(rtc_note)
        pc = self.cfg.policy
        self.delay = DelayInjector(pc.delay_spec(), pc.inject_delay_mode, pc.seed)
        if self.delay.active:
            self.get_logger().info(f"injected inference delay {pc.delay_spec().label} ms "
                                   f"({pc.inject_delay_mode}, node clock)")
        self.worker = InferenceWorker(policy, (self.spec.T, self.spec.D), self._on_chunk, self._on_error,
                                      self._prefix_for if self.rtc is not None else None,
                                      self.delay, self._now)
        # a held chunk sleeps for the node-clock time left; under sim time the clock may run
        # ahead of wall time, so each clock jump (a /clock tick) may end the hold early
        self._clock_jumps = self.get_clock().create_jump_callback(
            JumpThreshold(min_forward=Duration(nanoseconds=1), min_backward=None,
                          on_clock_change=True),
            post_callback=lambda _jump: self.worker.clock_advanced()) if self.delay.active else None
        self.requests = 0
        self.published = 0
        self.stale = 0
        self._last_problem = ""
        self._sensors = MutuallyExclusiveCallbackGroup()
        self._control = MutuallyExclusiveCallbackGroup()
        self._chunk_pub = self.create_publisher(JointTrajectory, T.ACTION_CHUNK, QoSProfile(depth=10))
        self._diag_pub = self.create_publisher(DiagnosticArray, T.DIAGNOSTICS, T.PUBLISH_DEPTH)
        for cam in cameras:
            self.create_subscription(Image, T.camera_image(self.cfg.policy.camera_source(cam)),
                                     self._image_cb(cam),
                                     qos_profile_sensor_data, callback_group=self._sensors)
        for arm in self.spec.arms:
            self.create_subscription(PoseStamped, T.ee_pose(arm), self._pose_cb(arm),
                                     qos_profile_sensor_data, callback_group=self._sensors)
            self.create_subscription(Float64, T.gripper_state(arm), self._gripper_cb(arm),
                                     qos_profile_sensor_data, callback_group=self._sensors)
        for name in objects:
            self.create_subscription(PoseStamped, T.object_pose(name), self._object_cb(name),
                                     qos_profile_sensor_data, callback_group=self._sensors)
        self.create_subscription(String, T.INSTRUCTION, self._instruction_cb, 10,
                                 callback_group=self._control)
        self.create_subscription(String, T.EPISODE, self._episode_cb, 10, callback_group=self._control)
        self.create_subscription(Header, T.CHUNK_REQUEST, self._request_cb, 10,
                                 callback_group=self._control)
        self.get_logger().info(f"policy backend: {self.backend}; cameras {list(cameras)}"
                               + (f"; object poses {list(objects)} (privileged simulator "
                                  "state)" if objects else "")
                               + f"; policy loaded in {self._policy_s:.2f} s (text encoder "
                               f"{text_encoder_seconds():.2f} s)")

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    # -- sensor callbacks (cheap: store the latest) -----------------------------------------
    def _image_cb(self, cam: str):
        def cb(msg: Image) -> None:
            try:
                rgb = image_to_rgb(msg)
            except ValueError as exc:
                self._report("warn", f"camera {cam}: {exc}")
                return
            self.assembler.update_image(cam, from_stamp(msg.header.stamp), rgb)
        return cb

    def _pose_cb(self, arm: str):
        return self._stamped_pose_cb(f"{arm} ee_pose",
                                     lambda stamp, pose: self.assembler.update_pose(arm, stamp, pose))

    def _object_cb(self, name: str):
        return self._stamped_pose_cb(f"object {name} pose",
                                     lambda stamp, pose: self.assembler.update_object(name, stamp, pose))

    def _stamped_pose_cb(self, what: str, update):
        """A PoseStamped callback: the decoded (stamp, pose) to ``update``, a bad one reported."""
        def cb(msg: PoseStamped) -> None:
            try:
                pose, stamp = msg_to_pose(msg)
            except ValueError as exc:
                self._report("warn", f"{what}: {exc}")
                return
            update(stamp, pose)
        return cb

    def _gripper_cb(self, arm: str):
        def cb(msg: Float64) -> None:
            self.assembler.update_gripper(arm, self._now(), msg.data)
        return cb

    def _instruction_cb(self, msg: String) -> None:
        self.assembler.set_instruction(msg.data)

    def _episode_cb(self, msg: String) -> None:
        if msg.data.startswith("start"):
            # first: no chunk of the last episode is published once the policy and RTC reset
            self.worker.new_episode()  # reseeds the delay; drops chunks of the last episode
            self.policy.reset()
            if self.rtc is not None:
                self.rtc.clear()

    # -- chunk requests ---------------------------------------------------------------------
    def _request_cb(self, msg: Header) -> None:
        self.requests += 1
        received = time.perf_counter()
        try:
            obs = self.assembler.assemble(self._now())
        except StaleObservation as exc:
            self.stale += 1
            self._report("warn", str(exc), [("stale_observations", self.stale)])
            return
        self.worker.submit(InferenceRequest(obs.observation, obs.stamp, received, from_stamp(msg.stamp),
                                            self._now()))

    def _prefix_for(self, req: InferenceRequest):
        """Real-time chunking: the committed prefix of ``req`` (worker thread)."""
        return self.rtc.plan(req.obs_stamp, req.request_stamp)

    def _on_chunk(self, res: InferenceResult) -> None:
        self._chunk_pub.publish(chunk_to_msg(res.actions, res.request.obs_stamp, self.spec))
        if self.rtc is not None:
            self.rtc.published(res.actions, res.request.obs_stamp, res.request.request_stamp, self._now())
        self.published += 1
        e2e_ms = (time.perf_counter() - res.request.received_wall) * 1e3
        obs_age_ms = (self._now() - res.request.obs_stamp) * 1e3
        self._report("ok", f"chunk {res.seq} published", [
            ("seq", res.seq), ("infer_ms", f"{res.infer_ms:.2f}"), ("e2e_ms", f"{e2e_ms:.2f}"),
            ("queue_ms", f"{res.queue_ms:.2f}"), ("obs_age_ms", f"{obs_age_ms:.1f}"),
            ("requests", self.requests), ("published", self.published),
            ("stale_observations", self.stale), ("superseded", self.worker.superseded),
            ("failed", self.worker.failed), ("bad_actions", self.worker.bad_actions),
            ("backend", self.backend),
            ("rtc_frozen_steps", res.prefix.frozen_steps if res.prefix is not None else -1),
            ("rtc_prefix_steps", res.prefix.length if res.prefix is not None else 0),
            ("inject_delay_ms", f"{res.delay_ms:.1f}"), ("inject_overruns", self.delay.overruns),
            ("dropped_old_episode", self.worker.dropped_old_episode),
        ])

    def _on_error(self, req: InferenceRequest, exc: Exception) -> None:
        """A failed inference or a refused chunk (non-finite, complex or misshapen actions,
        counted in ``bad_actions``): reported on ``/diagnostics``, nothing is published on
        ``/action_chunk``."""
        self._report("error", f"inference failed: {type(exc).__name__}: {exc}",
                     [("failed", self.worker.failed), ("bad_actions", self.worker.bad_actions)])
        self.get_logger().error(f"inference failed: {exc}")

    def _report(self, level: str, message: str, values: list[tuple[str, object]] = ()) -> None:
        """``/diagnostics``: ``level`` is ``ok``, ``warn`` or ``error``."""
        self._diag_pub.publish(diagnostics_msg("policy_node", level, message, self.backend,
                                               values, self.get_clock().now().to_msg()))

    def destroy_node(self) -> None:
        if self._clock_jumps is not None:
            self._clock_jumps.unregister()
        self.worker.close(timeout_s=2.0)  # ends a held chunk at once
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    # callbacks only store data or hand a request to the inference thread, so one executor
    # thread serves them all (and exits at once on shutdown)
    return run_node(PolicyNode, args, name="policy_node")


if __name__ == "__main__":
    sys.exit(main())

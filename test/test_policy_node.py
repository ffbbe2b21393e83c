"""policy_node in-process (real rclpy, FastDDS on localhost, a real untrained LocalPolicy):
chunks answer requests with the docs/design.md layout, stale observations are rejected and
reported, and inference never blocks the node's callbacks."""
from __future__ import annotations

import threading
import time
from dataclasses import replace

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from rclpy.executors import MultiThreadedExecutor
from rclpy.parameter import Parameter
from sensor_msgs.msg import Image
from std_msgs.msg import Float64, Header, String
from trajectory_msgs.msg import JointTrajectory

from vla_contracts import topics as T
from hermite_vla_ros.config import flat_parameters, load_config
from hermite_vla_ros.messages import from_stamp, msg_to_chunk, to_stamp
from hermite_vla_ros.nodes.policy_node import PolicyNode, image_to_rgb
from hermite_vla_ros.policy.backend import create_policy, untrained_checkpoint

CFG = load_config("config/franka_sim.yaml")


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    return untrained_checkpoint(CFG, tmp_path_factory.mktemp("ckpt"))


class SlowPolicy:
    """A real LocalPolicy whose ``infer`` takes at least ``delay_s`` (a slow GPU box)."""

    def __init__(self, inner, delay_s: float) -> None:
        self.inner, self.delay_s, self.calls = inner, delay_s, 0

    @property
    def metadata(self):
        return self.inner.metadata

    def infer(self, obs):
        self.calls += 1
        time.sleep(self.delay_s)
        return self.inner.infer(obs)

    def reset(self):
        self.inner.reset()


class Harness:
    def __init__(self, checkpoint, policy=None, max_age=0.5):
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        params = [Parameter(k, value=list(v) if isinstance(v, tuple) else v)
                  for k, v in flat_parameters(CFG).items()]
        params += [Parameter("policy.checkpoint", value=str(checkpoint)),
                   Parameter("policy.max_obs_age_s", value=max_age)]
        self.node = PolicyNode(policy=policy, context=self.ctx, parameter_overrides=params)
        self.io = rclpy.create_node("test_io", context=self.ctx)
        self.chunks: list[JointTrajectory] = []
        self.diags: list[DiagnosticArray] = []
        self.io.create_subscription(JointTrajectory, T.ACTION_CHUNK, self.chunks.append, 10)
        self.io.create_subscription(DiagnosticArray, T.DIAGNOSTICS, self.diags.append, 50)
        self.pose = self.io.create_publisher(PoseStamped, T.ee_pose("arm"), 10)
        self.grip = self.io.create_publisher(Float64, T.gripper_state("arm"), 10)
        self.cams = {c: self.io.create_publisher(Image, T.camera_image(c), 10) for c in ("scene", "wrist")}
        self.instr = self.io.create_publisher(String, T.INSTRUCTION, 10)
        self.request = self.io.create_publisher(Header, T.CHUNK_REQUEST, 10)
        self.ex = MultiThreadedExecutor(num_threads=3, context=self.ctx)
        self.ex.add_node(self.node)
        self.ex.add_node(self.io)
        self.thread = threading.Thread(target=self.ex.spin, daemon=True)
        self.thread.start()
        assert wait_for(lambda: self.request.get_subscription_count() and self.pose.get_subscription_count()
                        and all(p.get_subscription_count() for p in self.cams.values()))

    def now(self) -> float:
        return self.node.get_clock().now().nanoseconds * 1e-9

    def publish_observation(self, stamp: float, x: float = 0.4) -> None:
        p = PoseStamped()
        p.header.stamp = to_stamp(stamp)
        p.pose.position.x, p.pose.orientation.w = x, 1.0
        self.pose.publish(p)
        self.grip.publish(Float64(data=0.0))
        for pub in self.cams.values():
            img = Image(height=96, width=96, encoding="rgb8", step=288,
                        data=np.full(96 * 96 * 3, 100, np.uint8).tobytes())
            img.header.stamp = to_stamp(stamp)
            pub.publish(img)
        self.instr.publish(String(data="pick up the red cube"))

    def close(self):
        self.ex.shutdown()
        self.thread.join(5)
        self.node.destroy_node()
        self.io.destroy_node()
        rclpy.shutdown(context=self.ctx)


def wait_for(pred, timeout=10.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.01)
    return False


def diag_values(d: DiagnosticArray) -> dict[str, str]:
    return {kv.key: kv.value for kv in d.status[0].values}


def test_chunk_answers_request_with_observation_stamp(checkpoint):
    h = Harness(checkpoint)
    try:
        stamp = h.now()
        h.publish_observation(stamp)
        assert wait_for(lambda: h.node.assembler.instruction and h.node.assembler.cameras
                        and all(c in h.node.assembler._images for c in ("scene", "wrist")))
        h.request.publish(Header(stamp=to_stamp(h.now())))
        assert wait_for(lambda: h.chunks)
        msg = h.chunks[0]
        chunk, chunk_stamp = msg_to_chunk(msg, CFG.chunk)
        assert chunk.shape == (50, 7) and np.all(np.isfinite(chunk))
        assert chunk_stamp == pytest.approx(stamp, abs=1e-6)
        assert msg.header.frame_id == "base"
        assert list(msg.joint_names) == [f"arm_{c}" for c in ("dx", "dy", "dz", "droll", "dpitch", "dyaw", "gripper")]
        assert from_stamp(msg.points[-1].time_from_start) == pytest.approx(50 / 30.0)
        assert wait_for(lambda: any("infer_ms" in diag_values(d) for d in h.diags))
        vals = next(diag_values(d) for d in h.diags if "infer_ms" in diag_values(d))
        assert float(vals["infer_ms"]) > 0 and float(vals["e2e_ms"]) >= float(vals["infer_ms"])
        assert "UNTRAINED" not in vals["backend"]  # a checkpoint was configured
    finally:
        h.close()


def test_stale_observation_is_rejected_and_reported(checkpoint):
    h = Harness(checkpoint, max_age=0.2)
    try:
        h.publish_observation(h.now() - 1.0)  # 1 s old proprioception and images
        assert wait_for(lambda: "arm" in h.node.assembler._poses)
        h.request.publish(Header(stamp=to_stamp(h.now())))
        assert wait_for(lambda: any("ee_pose" in d.status[0].message for d in h.diags))
        warn = next(d.status[0] for d in h.diags if "ee_pose" in d.status[0].message)
        assert warn.level == DiagnosticStatus.WARN and "max_age_s=0.2" in warn.message and "camera scene" in warn.message
        time.sleep(0.2)
        assert h.chunks == [] and h.node.stale == 1
    finally:
        h.close()


def test_inference_does_not_block_callbacks(checkpoint):
    inner, _ = create_policy(replace(CFG, policy=replace(CFG.policy, checkpoint=str(checkpoint))))
    slow = SlowPolicy(inner, delay_s=3.0)  # long enough for a loaded 2-core CI machine
    h = Harness(checkpoint, policy=slow, max_age=5.0)
    try:
        h.publish_observation(h.now(), x=0.4)
        assert wait_for(lambda: "arm" in h.node.assembler._poses and h.node.assembler.instruction)
        h.request.publish(Header(stamp=to_stamp(h.now())))
        assert wait_for(lambda: h.node.worker.busy and slow.calls == 1)
        # while the first chunk is being computed, sensor callbacks keep running ...
        t_new = h.now()
        h.publish_observation(t_new, x=0.6)
        assert wait_for(lambda: h.node.assembler._poses["arm"][0] == pytest.approx(t_new, abs=1e-6), 1.5)
        # ... and two more requests: the second supersedes the first (latest wins)
        h.request.publish(Header(stamp=to_stamp(h.now())))
        h.request.publish(Header(stamp=to_stamp(h.now())))
        assert wait_for(lambda: h.node.requests == 3, 1.0)
        assert h.chunks == []  # the slow chunk is still in progress
        assert wait_for(lambda: len(h.chunks) == 2, 10.0)
        assert h.node.worker.superseded == 1 and slow.calls == 2
        assert from_stamp(h.chunks[1].header.stamp) == pytest.approx(t_new, abs=1e-6)
    finally:
        h.close()


def test_image_conversion_rejects_unknown_encoding():
    img = Image(height=2, width=2, encoding="mono8", step=2, data=bytes(4))
    with pytest.raises(ValueError, match="use 'rgb8' or 'bgr8'"):
        image_to_rgb(img)
    bgr = Image(height=1, width=2, encoding="bgr8", step=6, data=bytes([1, 2, 3, 4, 5, 6]))
    assert image_to_rgb(bgr).tolist() == [[[3, 2, 1], [6, 5, 4]]]


def test_remote_backend_through_a_real_policy_server(checkpoint):
    """policy.backend=remote: the node's chunks come from a websocket policy server."""
    from policy_server.local_policy import LocalPolicy
    from policy_server.server.config import ServerConfig
    from policy_server.server.server import ServerThread

    served = LocalPolicy.from_checkpoint(checkpoint, warmup=False)
    with ServerThread(served, ServerConfig(host="127.0.0.1", port=0)) as server:
        cfg = replace(CFG, policy=replace(CFG.policy, backend="remote", url=server.url))
        policy, desc = create_policy(cfg)
        assert desc == f"remote policy server {server.url}"
        h = Harness(checkpoint, policy=policy)
        try:
            h.publish_observation(h.now())
            assert wait_for(lambda: "arm" in h.node.assembler._poses and h.node.assembler.instruction
                            and len(h.node.assembler._images) == 2)
            h.request.publish(Header(stamp=to_stamp(h.now())))
            assert wait_for(lambda: h.chunks, 10.0)
            chunk, _ = msg_to_chunk(h.chunks[0], CFG.chunk)
            assert chunk.shape == (50, 7)
        finally:
            h.close()
            policy.close()
    with pytest.raises(ValueError, match="must start with ws:// or wss://"):
        replace(CFG.policy, backend="remote", url="http://x")

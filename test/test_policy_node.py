"""policy_node in-process (real rclpy, FastDDS on localhost, a real untrained LocalPolicy):
chunks answer requests with the docs/design.md layout, stale observations are rejected and
reported, and inference never blocks the node's callbacks. A private probed domain per test
(conftest ``ros``); every wait is on the message or state it needs."""
from __future__ import annotations

import threading
from dataclasses import replace

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import Image
from std_msgs.msg import Float64, Header, String
from trajectory_msgs.msg import JointTrajectory

from vla_contracts import topics as T
from hermite_vla_ros.config import load_config
from hermite_vla_ros.messages import from_stamp, msg_to_chunk, to_stamp
from hermite_vla_ros.nodes.policy_node import PolicyNode
from vla_contracts.images import image_to_rgb
from hermite_vla_ros.policy.backend import create_policy, untrained_checkpoint
from ros_fixtures import values_of, wait_for

CFG = load_config("config/franka_sim.yaml")


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    return untrained_checkpoint(CFG, tmp_path_factory.mktemp("ckpt"))


class GatedPolicy:
    """A real LocalPolicy whose first ``infer`` blocks until the test opens ``gate`` (a slow
    GPU box, for exactly as long as the test needs; at most ``max_block_s``)."""

    def __init__(self, inner, max_block_s: float = 120.0) -> None:
        self.inner, self.max_block_s, self.calls = inner, max_block_s, 0
        self.gate = threading.Event()

    @property
    def metadata(self):
        return self.inner.metadata

    def infer(self, obs):
        self.calls += 1
        self.gate.wait(self.max_block_s)
        return self.inner.infer(obs)

    def reset(self):
        self.inner.reset()


class Harness:
    """policy_node plus a test I/O node (sensor publishers, chunk and diagnostics recorders),
    spun by the ``ros`` fixture. ``max_age`` is generous except where staleness is the point."""

    def __init__(self, ros, checkpoint, policy=None, max_age=30.0):
        self.node = ros.make(PolicyNode, CFG, policy=policy, params={
            "policy.checkpoint": str(checkpoint), "policy.max_obs_age_s": max_age})
        self.io = ros.node("test_io")
        self.chunks: list[JointTrajectory] = []
        self.diags: list[DiagnosticArray] = []
        self.io.create_subscription(JointTrajectory, T.ACTION_CHUNK, self.chunks.append, 10)
        self.io.create_subscription(DiagnosticArray, T.DIAGNOSTICS, self.diags.append, 50)
        self.pose = self.io.create_publisher(PoseStamped, T.ee_pose("arm"), 10)
        self.grip = self.io.create_publisher(Float64, T.gripper_state("arm"), 10)
        self.cams = {c: self.io.create_publisher(Image, T.camera_image(c), 10) for c in ("scene", "wrist")}
        self.instr = self.io.create_publisher(String, T.INSTRUCTION, 10)
        self.request = self.io.create_publisher(Header, T.CHUNK_REQUEST, 10)
        ros.spin()
        wait_for(lambda: self.request.get_subscription_count() and self.pose.get_subscription_count()
                 and all(p.get_subscription_count() for p in self.cams.values()),
                 what="policy_node's subscriptions to match the test publishers")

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

    def observed(self, stamp: float) -> bool:
        """policy_node holds this stamp's pose, both camera images and the instruction."""
        a = self.node.assembler
        return bool(a.instruction and "arm" in a._poses
                    and a._poses["arm"][0] == pytest.approx(stamp, abs=1e-6)
                    and all(c in a._images for c in ("scene", "wrist")))


def diag_values(d: DiagnosticArray) -> dict[str, str]:
    return values_of(d.status[0])


def test_chunk_answers_request_with_observation_stamp(ros, checkpoint):
    h = Harness(ros, checkpoint)
    stamp = h.now()
    h.publish_observation(stamp)
    wait_for(lambda: h.observed(stamp), what="the observation at policy_node")
    h.request.publish(Header(stamp=to_stamp(h.now())))
    wait_for(lambda: h.chunks, what="a chunk on /policy/action_chunk")
    msg = h.chunks[0]
    chunk, chunk_stamp = msg_to_chunk(msg, CFG.chunk)
    assert chunk.shape == (50, 7) and np.all(np.isfinite(chunk))
    assert chunk_stamp == pytest.approx(stamp, abs=1e-6)
    assert msg.header.frame_id == "base"
    assert list(msg.joint_names) == [f"arm_{c}" for c in ("dx", "dy", "dz", "droll", "dpitch", "dyaw", "gripper")]
    assert from_stamp(msg.points[-1].time_from_start) == pytest.approx(50 / 30.0)
    vals = wait_for(lambda: next((v for v in map(diag_values, h.diags) if "infer_ms" in v), None),
                    what="a diagnostic with infer_ms")
    assert float(vals["infer_ms"]) > 0 and float(vals["e2e_ms"]) >= float(vals["infer_ms"])
    assert "UNTRAINED" not in vals["backend"]  # a checkpoint was configured


def test_stale_observation_is_rejected_and_reported(ros, checkpoint):
    h = Harness(ros, checkpoint, max_age=0.2)
    old = h.now() - 1.0
    h.publish_observation(old)  # 1 s old proprioception and images
    wait_for(lambda: h.observed(old), what="the old observation at policy_node")
    h.request.publish(Header(stamp=to_stamp(h.now())))
    warn = wait_for(lambda: next((d.status[0] for d in h.diags if "ee_pose" in d.status[0].message),
                                 None), what="a diagnostic about the stale ee_pose")
    assert warn.level == DiagnosticStatus.WARN and "max_age_s=0.2" in warn.message and "camera scene" in warn.message
    assert h.node.stale == 1
    # nothing was computed from it: fresh observations get chunks (retried while a loaded
    # machine makes one older than 0.2 s), and the first chunk carries a fresh stamp
    fresh = []
    for _ in range(20):
        fresh.append(h.now())
        h.publish_observation(fresh[-1])
        wait_for(lambda: h.observed(fresh[-1]), what="a fresh observation at policy_node")
        stale = h.node.stale
        h.request.publish(Header(stamp=to_stamp(h.now())))
        wait_for(lambda: h.chunks or h.node.stale > stale, what="a chunk or a stale report")
        if h.chunks:
            break
    assert h.chunks, f"20 fresh observations were all stale ({h.node.stale} stale reports)"
    _, first = msg_to_chunk(h.chunks[0], CFG.chunk)
    assert first != pytest.approx(old, abs=1e-6) and first == pytest.approx(fresh[-1], abs=1e-6)


def test_inference_does_not_block_callbacks(ros, checkpoint):
    inner, _ = create_policy(replace(CFG, policy=replace(CFG.policy, checkpoint=str(checkpoint))))
    gated = GatedPolicy(inner)  # the first chunk is computed until the test opens the gate
    h = Harness(ros, checkpoint, policy=gated, max_age=120.0)
    try:
        t0 = h.now()
        h.publish_observation(t0, x=0.4)
        wait_for(lambda: h.observed(t0), what="the first observation at policy_node")
        h.request.publish(Header(stamp=to_stamp(h.now())))
        wait_for(lambda: h.node.worker.busy and gated.calls == 1, what="inference to start")
        # while the first chunk is being computed, sensor callbacks keep running ...
        t_new = h.now()
        h.publish_observation(t_new, x=0.6)
        wait_for(lambda: h.observed(t_new), what="the new observation during inference")
        # ... and two more requests: the second supersedes the first (latest wins)
        h.request.publish(Header(stamp=to_stamp(h.now())))
        h.request.publish(Header(stamp=to_stamp(h.now())))
        wait_for(lambda: h.node.requests == 3, what="3 requests counted during inference")
        assert h.chunks == [] and gated.calls == 1  # the first chunk is still in progress
    finally:
        gated.gate.set()
    wait_for(lambda: len(h.chunks) == 2, what="2 chunks once inference is released")
    assert h.node.worker.superseded == 1 and gated.calls == 2
    assert from_stamp(h.chunks[1].header.stamp) == pytest.approx(t_new, abs=1e-6)


def test_image_conversion_rejects_unknown_encoding():
    img = Image(height=2, width=2, encoding="mono8", step=2, data=bytes(4))
    with pytest.raises(ValueError, match="use 'rgb8' or 'bgr8'"):
        image_to_rgb(img)
    bgr = Image(height=1, width=2, encoding="bgr8", step=6, data=bytes([1, 2, 3, 4, 5, 6]))
    assert image_to_rgb(bgr).tolist() == [[[3, 2, 1], [6, 5, 4]]]


def test_remote_backend_through_a_real_policy_server(ros, checkpoint):
    """policy.backend=remote: the node's chunks come from a websocket policy server."""
    from policy_server.local_policy import LocalPolicy
    from policy_server.server.config import ServerConfig
    from policy_server.server.server import ServerThread

    served = LocalPolicy.from_checkpoint(checkpoint, warmup=False)
    with ServerThread(served, ServerConfig(host="127.0.0.1", port=0)) as server:
        cfg = replace(CFG, policy=replace(CFG.policy, backend="remote", url=server.url))
        policy, desc = create_policy(cfg)
        assert desc == f"remote policy server {server.url}"
        try:
            h = Harness(ros, checkpoint, policy=policy)
            stamp = h.now()
            h.publish_observation(stamp)
            wait_for(lambda: h.observed(stamp), what="the observation at policy_node")
            h.request.publish(Header(stamp=to_stamp(h.now())))
            wait_for(lambda: h.chunks, what="a chunk from the remote policy")
            chunk, _ = msg_to_chunk(h.chunks[0], CFG.chunk)
            assert chunk.shape == (50, 7)
        finally:
            ros.stop()
            policy.close()
    with pytest.raises(ValueError, match="must start with ws:// or wss://"):
        replace(CFG.policy, backend="remote", url="http://x")

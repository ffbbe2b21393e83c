"""chunk_executor_node in-process over FastDDS (localhost): topics, services, seam stamps, sim time.

A harness node plays driver and policy: it publishes ``/clock`` (sim time), the measured
``/<arm>/ee_pose``, and answers every ``/executor/chunk_request`` with a chunk stamped with the
request's stamp; it records everything the executor publishes.
"""
from __future__ import annotations

import random
import threading
import time

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64, Header
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from vla_contracts import topics as T
from hermite_vla_ros.messages import chunk_to_msg, from_stamp, msg_to_pose, pose_to_msg, to_stamp
from hermite_vla_ros.nodes.chunk_executor_node import ChunkExecutorNode
from vla_contracts.chunk_spec import ChunkSpec
from vla_contracts.poses import Pose

HOME = Pose(np.array([0.45, 0.0, 0.35]), np.array([1.0, 0.0, 0.0, 0.0]))
RATE = 30.0


class Harness(Node):
    def __init__(self, spec: ChunkSpec, context) -> None:
        super().__init__("executor_harness", context=context)
        self.spec = spec
        self.lock = threading.Lock()
        self.sim = 0.0
        self.answer = True
        self.publish_pose = False
        self.cmds: dict[str, list] = {a: [] for a in spec.arms}
        self.grips: dict[str, list] = {a: [] for a in spec.arms}
        self.seams: list[float] = []
        self.requests: list[float] = []
        self.diags: list[dict] = []
        self.clock_pub = self.create_publisher(Clock, T.CLOCK, 10)
        self.pose_pub = {a: self.create_publisher(PoseStamped, T.ee_pose(a), 10) for a in spec.arms}
        self.chunk_pub = self.create_publisher(JointTrajectory, T.ACTION_CHUNK, 10)
        for a in spec.arms:
            self.create_subscription(PoseStamped, T.ee_command(a), self._cmd_cb(a), 100)
            self.create_subscription(Float64, T.gripper_command(a), self._grip_cb(a), 100)
        self.create_subscription(Header, T.SEAM, lambda m: self.seams.append(from_stamp(m.stamp)), 100)
        self.create_subscription(Header, T.CHUNK_REQUEST, self._request_cb, 100)
        self.create_subscription(DiagnosticArray, T.DIAGNOSTICS, self._diag_cb, 100)
        self.clients_ = {s: self.create_client(Trigger, s) for s in
                         (T.EXECUTOR_START, T.EXECUTOR_STOP, T.EXECUTOR_RESET)}

    def _cmd_cb(self, arm):
        def cb(msg):
            pose, stamp = msg_to_pose(msg)
            with self.lock:
                self.cmds[arm].append((stamp, pose.position.copy(), msg.header.frame_id))
        return cb

    def _grip_cb(self, arm):
        return lambda msg: self.grips[arm].append(msg.data)

    def _diag_cb(self, msg):
        for st in msg.status:
            if st.name == "chunk_executor":
                self.diags.append({kv.key: kv.value for kv in st.values})

    def _request_cb(self, msg: Header) -> None:
        stamp = from_stamp(msg.stamp)
        self.requests.append(stamp)
        if self.answer:
            self.chunk_pub.publish(chunk_to_msg(self.chunk(), stamp, self.spec))

    def chunk(self) -> np.ndarray:
        c = np.zeros((self.spec.T, self.spec.D))
        c[:, 0] = 0.001  # every arm: x += 1 mm per step (arm 0); arm 1 moves -y
        if len(self.spec.arms) == 2:
            c[:, 8] = -0.001
            c[:, 13] = 1.0
        return c

    def step(self) -> None:
        """Advance sim time by one chunk step and publish the clock (+ measured poses)."""
        self.sim += 1.0 / RATE
        clock = Clock()
        clock.clock = to_stamp(self.sim)
        self.clock_pub.publish(clock)
        if self.publish_pose:
            for a in self.spec.arms:
                self.pose_pub[a].publish(pose_to_msg(HOME, self.sim, "base"))

    def set_params(self, params: list[Parameter]):
        client = AsyncParameterClient(self, "chunk_executor_node")
        assert client.wait_for_services(timeout_sec=10.0)
        fut = client.set_parameters(params)
        deadline = time.time() + 10.0
        while not fut.done() and time.time() < deadline:
            time.sleep(0.01)
        assert fut.done(), "set_parameters did not answer"
        return fut.result().results

    def call(self, service: str) -> Trigger.Response:
        client = self.clients_[service]
        assert client.wait_for_service(timeout_sec=10.0), service
        fut = client.call_async(Trigger.Request())
        deadline = time.time() + 10.0
        while not fut.done() and time.time() < deadline:
            time.sleep(0.01)
        assert fut.done(), f"{service} did not answer"
        return fut.result()


@pytest.fixture
def ros():
    # a domain of its own above the 1..100 the suite's conftest draws from, so that other
    # ROS tests running at the same time on this host (same topic names) cannot cross-talk
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=random.SystemRandom().randint(101, 230))
    nodes = []
    executor = SingleThreadedExecutor(context=ctx)
    thread = threading.Thread(target=executor.spin, daemon=True)

    def make(spec: ChunkSpec, **executor_params):
        params = [Parameter("use_sim_time", value=True),
                  Parameter("chunk.T", value=spec.T), Parameter("chunk.W", value=spec.W),
                  Parameter("chunk.rate_hz", value=spec.rate_hz),
                  Parameter("chunk.arms", value=list(spec.arms))]
        params += [Parameter(f"executor.{k}", value=v) for k, v in executor_params.items()]
        node = ChunkExecutorNode(context=ctx, parameter_overrides=params)
        harness = Harness(spec, ctx)
        nodes.extend([node, harness])
        executor.add_node(node)
        executor.add_node(harness)
        thread.start()
        return node, harness

    yield make
    executor.shutdown(timeout_sec=5.0)
    if thread.is_alive():
        thread.join(timeout=5.0)
    for n in nodes:
        n.destroy_node()
    rclpy.shutdown(context=ctx)


def _run(h: Harness, steps: int, wall_per_step: float = 0.012) -> None:
    for _ in range(steps):
        h.step()
        time.sleep(wall_per_step)


def _wait_discovery(node: Node, h: Harness) -> None:
    deadline = time.time() + 10.0
    while time.time() < deadline:
        if (h.count_subscribers(T.CLOCK) and node.count_subscribers(T.ee_pose("arm" if "arm" in h.spec.arms else h.spec.arms[0]))
                and h.count_publishers(T.ee_command(h.spec.arms[0]))
                and node.count_subscribers(T.ACTION_CHUNK)):
            return
        time.sleep(0.05)
    pytest.fail("DDS discovery between executor node and harness did not complete")


def test_node_topics_services_seams_and_sim_time(ros):
    spec = ChunkSpec(T=10, W=5, rate_hz=RATE)
    node, h = ros(spec, autostart=False, diagnostics_period_s=0.2)
    _wait_discovery(node, h)
    _run(h, 15)
    assert all(not v for v in h.cmds.values()), "commanded before any measured pose"
    assert not h.requests

    assert h.call(T.EXECUTOR_START).success  # remembered until a pose arrives
    h.publish_pose = True
    _run(h, 90)
    cmds = h.cmds["arm"]
    assert len(cmds) > 40 and len(h.requests) >= 5 and len(h.seams) >= 4
    stamps = np.array([c[0] for c in cmds])
    assert np.all(np.diff(stamps) > 0) and stamps[-1] <= h.sim + 1e-6  # sim time, not wall
    assert stamps[-1] > 2.0 and time.time() > 0 and abs(stamps[-1] - h.sim) < 0.5
    assert cmds[0][2] == "base"
    np.testing.assert_allclose(cmds[0][1], HOME.position, atol=1e-12)  # held what it saw
    # every seam stamp is the stamp of a published command, and the arm moved +x
    cmd_stamps = set(np.round(stamps, 6))
    assert all(round(s, 6) in cmd_stamps for s in h.seams)
    xs = np.array([c[1][0] for c in cmds])
    # (ticks can coalesce on a loaded host: allow sub-0.2 mm wiggle, never a step back)
    assert xs[-1] > HOME.position[0] + 0.02 and np.diff(xs).min() > -2e-4, np.diff(xs).min()
    assert h.grips["arm"] and h.grips["arm"][-1] == 0.0
    diag = h.diags[-1]
    assert diag["state"] == "running" and int(diag["seams"]) >= 4
    assert float(diag["latency_estimate_s"]) < 0.5

    # the seam strategy switches at run time; fixed keys and bad values are refused
    (ok,) = h.set_params([Parameter("executor.blend", value="hermite")])
    assert ok.successful
    (bad,) = h.set_params([Parameter("executor.blend", value="smooth")])
    assert not bad.successful and "'crossfade'" in bad.reason
    (fixed,) = h.set_params([Parameter("chunk.T", value=20)])
    assert not fixed.successful and "restart" in fixed.reason
    (fixed,) = h.set_params([Parameter("executor.control_rate_hz", value=250.0)])
    assert not fixed.successful and "blend_steps" in fixed.reason
    n_seams = len(h.seams)
    _run(h, 30)
    assert h.diags[-1]["blend"] == "hermite" and len(h.seams) > n_seams

    # a malformed chunk is rejected with a counted reason, nothing executed from it
    bad = chunk_to_msg(h.chunk(), h.sim, spec)
    bad.joint_names = ["x"] * spec.D
    h.chunk_pub.publish(bad)
    _run(h, 12)
    assert int(h.diags[-1]["rejected.malformed_msg"]) == 1
    assert "joint_names" in h.diags[-1]["last_reject"]

    # stop: decelerates, holds, asks for nothing more
    assert h.call(T.EXECUTOR_STOP).success
    n_req = len(h.requests)
    _run(h, 30)
    assert len(h.requests) == n_req and h.diags[-1]["state"] == "holding"
    last = [c[1] for c in h.cmds["arm"][-5:]]
    assert np.ptp(np.array(last), axis=0).max() == 0.0

    # reset: re-anchors on the next measured pose (back at HOME), start resumes requests
    t_reset = h.sim
    assert h.cmds["arm"][-1][1][0] > HOME.position[0] + 0.02  # stopped away from HOME
    assert h.call(T.EXECUTOR_RESET).success
    assert h.call(T.EXECUTOR_START).success
    _run(h, 30)
    assert len(h.requests) > n_req
    after = [c for c in h.cmds["arm"] if c[0] > t_reset]
    # (ticks before the service was handled still hold the old pose)
    assert any(np.allclose(c[1], HOME.position, atol=1e-12) for c in after)  # the measured pose


def test_node_bimanual_one_chunk_drives_two_arms(ros):
    spec = ChunkSpec(T=10, W=5, rate_hz=RATE, arms=("left", "right"))
    node, h = ros(spec, blend="hermite", autostart=True)
    _wait_discovery(node, h)
    h.publish_pose = True
    _run(h, 60)
    left, right = h.cmds["left"], h.cmds["right"]
    assert len(left) > 30 and len(right) > 30
    assert left[-1][1][0] > HOME.position[0] + 0.01 and abs(left[-1][1][1]) < 1e-9
    assert right[-1][1][1] < -0.01 and abs(right[-1][1][0] - HOME.position[0]) < 1e-9
    assert h.grips["right"][-1] == 1.0 and h.grips["left"][-1] == 0.0
    assert len(h.seams) >= 3

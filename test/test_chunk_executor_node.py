"""chunk_executor_node in-process over FastDDS (localhost): topics, services, seam stamps, sim time.

A harness node plays driver and policy: it publishes ``/clock`` (sim time), the measured
``/<arm>/ee_pose``, and answers every ``/executor/chunk_request`` with a chunk stamped with the
request's stamp; it records everything the executor publishes. The clock is stepped in
lock-step with the executor (the next /clock goes once the executor ticked on the last one and
what it published has arrived), so a loaded machine slows the test down but cannot coalesce
ticks or leave a message in flight when an assertion looks.
"""
from __future__ import annotations

import threading

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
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
from ros_fixtures import call_service, wait_for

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
        self.counted = (0, 0)  # requests, seams received before the core's stats last restarted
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

    def step(self, by_s: float | None = None) -> None:
        """Advance sim time by one chunk step (or ``by_s`` s) and publish the clock (+
        measured poses)."""
        self.sim += 1.0 / RATE if by_s is None else by_s
        clock = Clock()
        clock.clock = to_stamp(self.sim)
        self.clock_pub.publish(clock)
        if self.publish_pose:
            for a in self.spec.arms:
                self.pose_pub[a].publish(pose_to_msg(HOME, self.sim, "base"))

    def set_params(self, params: list[Parameter]):
        client = AsyncParameterClient(self, "chunk_executor_node")
        wait_for(lambda: client.wait_for_services(timeout_sec=0.1), what="the parameter services")
        fut = client.set_parameters(params)
        wait_for(fut.done, what=f"set_parameters {[p.name for p in params]}")
        return fut.result().results

    def call(self, service: str) -> Trigger.Response:
        return call_service(self.clients_[service])


@pytest.fixture
def ros_exec(ros):
    """``make(spec, **executor_params)``: chunk_executor_node + harness on the ``ros`` fixture."""

    def make(spec: ChunkSpec, **executor_params):
        params = {"use_sim_time": True, "chunk.T": spec.T, "chunk.W": spec.W,
                  "chunk.rate_hz": spec.rate_hz, "chunk.arms": list(spec.arms)}
        params.update({f"executor.{k}": v for k, v in executor_params.items()})
        node = ros.make(ChunkExecutorNode, params=params)
        harness = ros.add(Harness(spec, ros.context))
        ros.spin()
        return node, harness

    return make


def _delivered(node: ChunkExecutorNode, h: Harness) -> bool:
    """Every request and seam the executor published has arrived at the harness (the core's
    counters restart at a reset: ``h.counted`` holds what arrived before)."""
    req, seams = h.counted
    return (len(h.requests) == req + node.core.stats.requests
            and len(h.seams) == seams + node.core.stats.seams)


def _in_flight(node: ChunkExecutorNode, h: Harness) -> str:
    return (f"requests {len(h.requests)}/{h.counted[0]}+{node.core.stats.requests}, seams "
            f"{len(h.seams)}/{h.counted[1]}+{node.core.stats.seams}, ticks {node.ticks}, "
            f"sim {h.sim:.3f} s")


def _run(node: ChunkExecutorNode, h: Harness, steps: int, commanding: bool = True) -> None:
    """Step sim time ``steps`` control periods in lock-step with the executor: each /clock
    goes once the executor ticked on the previous one. Then wait until every request and seam
    it published has arrived and, when ``commanding``, its command for the last tick."""
    for _ in range(steps):
        ticks = node.ticks
        h.step()
        wait_for(lambda: node.ticks > ticks, what=f"an executor tick at sim {h.sim:.3f} s",
                 detail=lambda: _in_flight(node, h))
    wait_for(lambda: _delivered(node, h), what="every published request and seam at the harness",
             detail=lambda: _in_flight(node, h))
    if commanding:
        arms = h.spec.arms
        # (each tick sends a pose and a gripper command per arm: both must have arrived)
        wait_for(lambda: all(h.cmds[a] and abs(h.cmds[a][-1][0] - h.sim) < 1e-6
                             and len(h.grips[a]) == len(h.cmds[a]) for a in arms),
                 lock=h.lock, what=f"the commands for the tick at sim {h.sim:.3f} s",
                 detail=lambda: {a: (h.cmds[a][-1][0] if h.cmds[a] else None, len(h.cmds[a]),
                                     len(h.grips[a])) for a in arms})


def _diag(h: Harness, pred, what: str) -> dict:
    """Wait for the newest chunk_executor diagnostics to satisfy ``pred``; return them."""
    wait_for(lambda: h.diags and pred(h.diags[-1]), what=what,
             detail=lambda: h.diags[-1] if h.diags else None)
    return h.diags[-1]


def _wait_discovery(node: Node, h: Harness) -> None:
    wait_for(lambda: (h.count_subscribers(T.CLOCK) and node.count_subscribers(T.ee_pose(h.spec.arms[0]))
                      and h.count_publishers(T.ee_command(h.spec.arms[0]))
                      and node.count_subscribers(T.ACTION_CHUNK)),
             what="DDS discovery between executor node and harness")


def test_node_topics_services_seams_and_sim_time(ros_exec):
    spec = ChunkSpec(T=10, W=5, rate_hz=RATE)
    node, h = ros_exec(spec, autostart=False, diagnostics_period_s=0.2)
    _wait_discovery(node, h)
    _run(node, h, 15, commanding=False)
    assert all(not v for v in h.cmds.values()), "commanded before any measured pose"
    assert not h.requests

    assert h.call(T.EXECUTOR_START).success  # remembered until a pose arrives
    h.publish_pose = True
    _run(node, h, 90)
    cmds = h.cmds["arm"]
    assert len(cmds) > 40 and len(h.requests) >= 5 and len(h.seams) >= 4
    stamps = np.array([c[0] for c in cmds])
    assert np.all(np.diff(stamps) > 0) and stamps[-1] <= h.sim + 1e-6  # sim time, not wall
    assert stamps[-1] > 2.0 and abs(stamps[-1] - h.sim) < 0.5
    assert cmds[0][2] == "base"
    np.testing.assert_allclose(cmds[0][1], HOME.position, atol=1e-12)  # held what it saw
    # every seam stamp is the stamp of a published command, and the arm moved +x
    cmd_stamps = set(np.round(stamps, 6))
    assert all(round(s, 6) in cmd_stamps for s in h.seams)
    xs = np.array([c[1][0] for c in cmds])
    assert xs[-1] > HOME.position[0] + 0.02 and np.diff(xs).min() > -2e-4, np.diff(xs).min()
    assert h.grips["arm"] and h.grips["arm"][-1] == 0.0
    diag = _diag(h, lambda d: d["state"] == "running" and int(d["seams"]) >= 4,
                 "diagnostics: running, >= 4 seams")
    assert float(diag["latency_estimate_s"]) < 0.5

    # the seam strategy switches at run time; fixed keys and bad values are refused
    (ok,) = h.set_params([Parameter("executor.blend", value="hermite")])
    assert ok.successful
    (bad,) = h.set_params([Parameter("executor.blend", value="smooth")])
    assert not bad.successful and "'crossfade'" in bad.reason
    # (fixed keys are read-only in the node's schema: rclpy refuses them, naming the key)
    (fixed,) = h.set_params([Parameter("chunk.T", value=20)])
    assert not fixed.successful and "read-only parameter: chunk.T" in fixed.reason
    (fixed,) = h.set_params([Parameter("executor.control_rate_hz", value=250.0)])
    assert not fixed.successful and "read-only parameter: executor.control_rate_hz" in fixed.reason
    n_seams = len(h.seams)
    _run(node, h, 30)
    _diag(h, lambda d: d["blend"] == "hermite", "diagnostics: blend=hermite")
    assert len(h.seams) > n_seams

    # a malformed chunk is rejected with a counted reason, nothing executed from it
    bad = chunk_to_msg(h.chunk(), h.sim, spec)
    bad.joint_names = ["x"] * spec.D
    h.chunk_pub.publish(bad)
    for _ in range(300):  # chunks are read by the ticks (nodes/chunk_intake.py)
        if node.malformed:
            break
        _run(node, h, 1)
    assert node.malformed == 1, "the malformed chunk was not read by 300 ticks"
    _run(node, h, 12)
    diag = _diag(h, lambda d: int(d["rejected.malformed_msg"]) >= 1,
                 "diagnostics: the malformed chunk counted")
    assert int(diag["rejected.malformed_msg"]) == 1
    assert "joint_names" in diag["last_reject"]

    # stop: decelerates, holds, asks for nothing more
    assert h.call(T.EXECUTOR_STOP).success
    wait_for(lambda: _delivered(node, h), what="every request published before the stop at the harness")
    n_req = len(h.requests)
    _run(node, h, 30)
    assert len(h.requests) == n_req
    _diag(h, lambda d: d["state"] == "holding", "diagnostics: holding after stop")
    with h.lock:
        last = [c[1] for c in h.cmds["arm"][-5:]]
    assert np.ptp(np.array(last), axis=0).max() == 0.0

    # reset: re-anchors on the next measured pose (back at HOME), start resumes requests
    t_reset = h.sim
    assert h.cmds["arm"][-1][1][0] > HOME.position[0] + 0.02  # stopped away from HOME
    assert h.call(T.EXECUTOR_RESET).success
    h.counted = (len(h.requests), len(h.seams))  # the core's counters restart (stopped: none in flight)
    assert h.call(T.EXECUTOR_START).success
    _run(node, h, 30)
    assert len(h.requests) > n_req
    after = [c for c in h.cmds["arm"] if c[0] > t_reset]
    # (ticks before the service was handled still hold the old pose)
    assert any(np.allclose(c[1], HOME.position, atol=1e-12) for c in after)  # the measured pose


def test_node_late_tick_resends_the_held_command_and_names_it(ros_exec):
    """Sim time leaps 0.3 s between two ticks while a chunk runs (a stalled tick, under
    ``max_tick_gap_s``): the node sends the held command again, resumes from rest within the
    limits, and says so on /diagnostics."""
    from motion_checks import Limits, check_commands

    spec = ChunkSpec(T=10, W=5, rate_hz=RATE)
    node, h = ros_exec(spec, autostart=True, diagnostics_period_s=0.2)
    _wait_discovery(node, h)
    h.publish_pose = True
    _run(node, h, 40)
    assert node.core.state == "running"
    ticks = node.ticks
    h.step(0.3)
    wait_for(lambda: node.ticks > ticks, what="the late tick")
    _run(node, h, 30)
    with h.lock:
        cmds = list(h.cmds["arm"])
    stamps = np.array([c[0] for c in cmds])
    k = int(np.argmax(np.diff(stamps) > 0.25)) + 1
    np.testing.assert_array_equal(cmds[k][1], cmds[k - 1][1])  # the held command, again
    assert cmds[-1][1][0] > cmds[k][1][0] + 0.005  # and on it went
    pos = np.array([c[1] for c in cmds])[:, None, :]
    quat = np.tile(HOME.quat_xyzw, (len(cmds), 1, 1))
    cfg = node.core.cfg
    bad = check_commands(stamps, pos, quat, Limits.from_config(cfg), from_rest=True,
                         period=1.0 / RATE, late_tick_factor=cfg.late_tick_factor)
    assert not bad, "; ".join(str(v) for v in bad[:5])
    diag = _diag(h, lambda d: int(d["late_ticks"]) == 1, "diagnostics: late_ticks 1")
    assert float(diag["last_late_tick_s"]) == pytest.approx(0.3, abs=1e-6)


def test_node_bimanual_one_chunk_drives_two_arms(ros_exec):
    spec = ChunkSpec(T=10, W=5, rate_hz=RATE, arms=("left", "right"))
    node, h = ros_exec(spec, blend="hermite", autostart=True)
    _wait_discovery(node, h)
    h.publish_pose = True
    _run(node, h, 60)
    left, right = h.cmds["left"], h.cmds["right"]
    assert len(left) > 30 and len(right) > 30
    assert left[-1][1][0] > HOME.position[0] + 0.01 and abs(left[-1][1][1]) < 1e-9
    assert right[-1][1][1] < -0.01 and abs(right[-1][1][0] - HOME.position[0]) < 1e-9
    assert h.grips["right"][-1] == 1.0 and h.grips["left"][-1] == 0.0
    assert len(h.seams) >= 3

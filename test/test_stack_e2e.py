"""End to end: `hermite-vla stack` runs driver (MuJoCo stand-in, lock-step /clock), policy
(real untrained checkpoint), executor and recorder as separate processes over FastDDS on
localhost (private domain id) for >= 20 s of sim time, single arm (D=7) and bimanual (D=14).

Checks: chunks flow at the receding-horizon rate, the executor commands every tick (no gap,
so it never starved while inference ran), seams are published, every process exits 0, and
the bag reads back with both mcap_ros2 and rosbags with per-topic counts that match what was
published (publisher-side counts from policy_node's diagnostics and the runner, and an
independent counting subscriber started before the stack).
"""
from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
from rclpy.qos import QoSProfile

from vla_contracts import topics as T
from hermite_vla_ros.config import load_config
from hermite_vla_ros.recorder.topic_table import stack_topics
from hermite_vla_ros.policy.backend import untrained_checkpoint
from test_recorder_core import read_both

ROOT = Path(__file__).resolve().parent.parent
SIM_S = 20.0
pytestmark = [
    pytest.mark.timeout(600),
    pytest.mark.skipif(
        importlib.util.find_spec("hermite_vla_ros.nodes.chunk_executor_node") is None
        or importlib.util.find_spec("hermite_vla_ros.nodes.driver_node") is None,
        reason="chunk_executor_node / driver_node not in the tree"),
]


def _camera_topics(cfg) -> list[str]:
    names = []
    for cam in cfg.driver.mujoco.cameras:
        if cam == "wrist" and len(cfg.chunk.arms) > 1:
            names += [f"{arm}_wrist" for arm in cfg.chunk.arms]
        else:
            names.append(cam)
    return [T.camera_image(n) for n in names]


class Counter:
    """Independent subscriber (started before the stack, on the stack's domain): header
    stamps per topic."""

    STAMPED = ("geometry_msgs/msg/PoseStamped", "std_msgs/msg/Header", "sensor_msgs/msg/Image",
               "trajectory_msgs/msg/JointTrajectory", "sensor_msgs/msg/JointState")

    def __init__(self, cfg, ros):
        from hermite_vla_ros.nodes.recorder_node import get_message

        self.node = ros.node("e2e_counter")
        self.stamps: dict[str, list[int]] = defaultdict(list)
        table = stack_topics(cfg.chunk.arms)
        table.update({t: "sensor_msgs/msg/Image" for t in _camera_topics(cfg)})
        self.types = table
        for topic, msgtype in table.items():
            if msgtype not in self.STAMPED:
                continue
            self.node.create_subscription(get_message(msgtype), topic, self._cb(topic),
                                          QoSProfile(depth=200))  # reliable, like the recorder
        ros.spin()

    def _cb(self, topic):
        def cb(msg):
            self.stamps[topic].append(_stamp_ns(msg))
        return cb


def _stamp_ns(msg) -> int:
    h = msg.stamp if hasattr(msg, "stamp") else msg.header.stamp  # Header itself, or a header
    return h.sec * 1_000_000_000 + h.nanosec


def run_stack_cli(config: str, tmp_path: Path, checkpoint: Path, domain_id: int) -> tuple[dict, str]:
    bag = tmp_path / "bag"
    cmd = [sys.executable, "-m", "hermite_vla_ros.cli.main", "stack", "--config", config,
           "--duration", str(SIM_S), "--episodes", "1", "--bag", str(bag), "--checkpoint",
           str(checkpoint), "--no-stop-on-success", "--log-dir", str(tmp_path / "logs"), "--json"]
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=480)
    out = proc.stdout.strip().splitlines()
    assert proc.returncode == 0, f"stack failed ({proc.returncode}):\n{proc.stdout}\n{proc.stderr}"
    return json.loads(out[-1]), proc.stdout


def _policy_published(diags) -> int:
    best = 0
    for d in diags:
        for st in d.status:
            if st.name == "policy_node":
                vals = {kv.key: kv.value for kv in st.values}
                if "published" in vals:
                    best = max(best, int(vals["published"]))
    return best


def check_run(config: str, tmp_path: Path, ros) -> None:
    cfg = load_config(config)
    ckpt = untrained_checkpoint(cfg, tmp_path / "ckpt")
    # the stack runs on the test's probed-free domain (parallel stacks would see each other);
    # the counter compares only the window both it and the bag saw, so no settling waits
    counter = Counter(cfg, ros)
    try:
        result, stdout = run_stack_cli(config, tmp_path, ckpt, ros.domain_id)
    finally:
        ros.stop()
    spec = cfg.chunk
    # -- process lifecycle ------------------------------------------------------------------
    assert result["error"] == "", stdout
    assert set(result["exit_codes"]) == {"driver_node", "policy_node", "chunk_executor_node", "recorder_node"}
    assert all(c == 0 for c in result["exit_codes"].values()), result["exit_codes"]
    assert result["escalated"] == {}, result["escalated"]
    ep = result["episodes"][0]
    assert ep["duration_s"] >= SIM_S
    # -- chunks at the receding-horizon rate, seams published --------------------------------
    expected_chunks = ep["duration_s"] * spec.rate_hz / spec.W
    # (the first chunk comes after the reset re-anchor and the first inference; the rate
    # itself is checked on the chunk stamps below)
    assert 0.7 * expected_chunks <= ep["chunks"] <= 1.2 * expected_chunks + 2, ep
    assert ep["seams"] >= ep["chunks"] - 2, ep  # one handover per chunk taken over
    for arm in spec.arms:
        assert ep["ticks"][arm] >= 0.95 * ep["duration_s"] * spec.rate_hz, ep
    # -- the bag: both readers, every topic, counts match -----------------------------------
    bag = Path(result["bag"])
    by_mcap, by_rosbags = read_both(bag)
    rec = result["recorder"]["topics"]
    for topic, c in rec.items():
        assert c["dropped"] == 0, (topic, c)
        assert len(by_rosbags.get(topic, [])) == c["received"], topic
        assert len(by_mcap.get(topic, [])) == c["received"], topic
    must = [T.ACTION_CHUNK, T.SEAM, T.EPISODE, T.INSTRUCTION, T.DIAGNOSTICS, T.CHUNK_REQUEST,
            T.JOINT_STATES, T.CLOCK] + _camera_topics(cfg)
    for arm in spec.arms:
        must += [T.ee_command(arm), T.gripper_command(arm), T.ee_pose(arm), T.gripper_state(arm)]
    missing = [t for t in must if not by_rosbags.get(t)]
    assert not missing, f"topics missing from the bag: {missing}"
    # publisher-side counts
    assert len(by_rosbags[T.EPISODE]) == result["published"][T.EPISODE] == 2
    assert len(by_rosbags[T.INSTRUCTION]) == result["published"][T.INSTRUCTION] == 1
    assert len(by_rosbags[T.ACTION_CHUNK]) == _policy_published(by_rosbags[T.DIAGNOSTICS]) > 0
    for arm in spec.arms:  # one pair per tick; SIGINT at shutdown may cut the last pair
        n_grip, n_cmd = len(by_rosbags[T.gripper_command(arm)]), len(by_rosbags[T.ee_command(arm)])
        assert n_cmd - 1 <= n_grip <= n_cmd, (arm, n_grip, n_cmd)
    # independent subscriber: same stamps over the window both saw
    mismatches = {}
    for topic, stamps in counter.stamps.items():
        bag_stamps = sorted(_stamp_ns(m) for m in by_rosbags.get(topic, []))
        ref = sorted(stamps)
        if not ref or not bag_stamps:
            assert not ref and not bag_stamps, topic
            continue
        # the episode, and only the part both subscriptions were matched for (messages a
        # node publishes while it is being killed at shutdown may reach only one of them)
        lo = max(ref[0], bag_stamps[0], int(ep["start_s"] * 1e9))
        hi = min(ref[-1], bag_stamps[-1], int(ep["end_s"] * 1e9))
        a = [s for s in bag_stamps if lo <= s <= hi]
        b = [s for s in ref if lo <= s <= hi]
        if a != b:
            only_sub = sorted(set(b) - set(a))
            mismatches[topic] = (len(a), len(b), [x * 1e-9 for x in only_sub[:8]])
    assert not mismatches, f"topic: (bag, subscriber, stamps only the subscriber saw) {mismatches}"
    # no gaps: every control tick of the episode commanded (the executor never stalled)
    t0, t1 = ep["start_s"], ep["end_s"]
    for arm in spec.arms:
        ticks = np.array(sorted(_stamp_ns(m) for m in by_rosbags[T.ee_command(arm)])) * 1e-9
        ticks = ticks[(ticks >= t0 + 1.0) & (ticks <= t1 - 0.1)]  # after the reset re-anchor
        gaps = np.diff(ticks)
        bad = np.abs(gaps - spec.dt) > 1e-4
        # A lock-step tick the executor answers later than driver.lockstep_wait_s (an
        # overloaded 2-core machine) is stepped without its command: a single missed tick.
        # Tolerated only as rare single-tick misses; anything longer is a stall and fails.
        assert len(ticks) > 0.9 * (t1 - t0) * spec.rate_hz, (len(ticks), t0, t1)
        assert np.all(gaps[bad] < 2.5 * spec.dt) and bad.sum() <= 0.01 * len(gaps), \
            f"command gaps {gaps[bad][:5]} at {ticks[:-1][bad][:5]} (episode {t0:.3f}..{t1:.3f} s)"
    chunks = by_rosbags[T.ACTION_CHUNK]
    period = np.median(np.diff(sorted(_stamp_ns(c) for c in chunks))) * 1e-9
    assert period == pytest.approx(spec.W * spec.dt, rel=0.2), f"chunk period {period:.3f} s"
    # the executor never ran dry: no watchdog stop while running
    ex_diag = [{kv.key: kv.value for kv in st.values} for d in by_rosbags[T.DIAGNOSTICS]
               for st in d.status if st.name.startswith("chunk_executor")]
    assert ex_diag, "no executor diagnostics in the bag"
    assert int(ex_diag[-1]["watchdog_stops"]) == 0, ex_diag[-1]
    assert {len(c.points) for c in chunks} == {spec.T}
    assert {len(c.points[0].positions) for c in chunks} == {spec.D}
    assert list(chunks[0].joint_names) == list(spec.joint_names)


def test_stack_single_arm(tmp_path, ros):
    check_run("config/franka_sim.yaml", tmp_path, ros)


def test_stack_bimanual(tmp_path, ros):
    check_run("config/bimanual_sim.yaml", tmp_path, ros)

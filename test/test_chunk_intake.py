"""The executor node's chunk intake (hermite_vla_ros/nodes/chunk_intake.py) over a real
rclpy publisher and polled raw subscription: above 400 Hz a chunk's reading and submission
are two stages after two ticks, never more than one per period and never at the tick; below,
every waiting chunk is submitted at the tick, in order; malformed bytes are named."""
from __future__ import annotations

import numpy as np

from ros_fixtures import wait_for


def _setup(ros, period_s: float):
    from rclpy.qos import QoSProfile
    from trajectory_msgs.msg import JointTrajectory

    from hermite_vla_ros.config import load_config
    from hermite_vla_ros.nodes.chunk_intake import ChunkIntake
    from hermite_vla_ros.nodes.polled_inputs import PolledGroup
    from vla_contracts import topics as T

    spec = load_config("franka_sim").chunk
    node = ros.node("chunk_intake_probe")
    pub = node.create_publisher(JointTrajectory, T.ACTION_CHUNK, 10)
    sub = node.create_subscription(JointTrajectory, T.ACTION_CHUNK, lambda raw: None,
                                   QoSProfile(depth=10), raw=True, callback_group=PolledGroup())
    arrived: list[int] = []  # a plain subscription on the same topic: what was delivered
    node.create_subscription(JointTrajectory, T.ACTION_CHUNK, lambda m: arrived.append(1), 10)
    ros.spin()
    wait_for(lambda: pub.get_subscription_count() >= 2, what="both subscriptions matched")
    got: list[tuple[np.ndarray, float]] = []
    bad: list[str] = []
    intake = ChunkIntake(sub, spec, period_s, lambda c, s: got.append((c, s)), bad.append)
    return spec, pub, arrived, intake, got, bad


def _publish_three(spec, pub, arrived):
    """Three chunks, the second malformed (wrong joint names); returns the good ones."""
    from hermite_vla_ros.messages import chunk_to_msg

    rng = np.random.default_rng(5)
    sent = []
    for k, stamp in enumerate((10.0, 10.5, 11.0)):
        chunk = rng.normal(0, 0.003, (spec.T, spec.D))
        msg = chunk_to_msg(chunk, stamp, spec)
        if k == 1:
            msg.joint_names = ["x"] * spec.D
        else:
            sent.append((chunk, stamp))
        pub.publish(msg)
    wait_for(lambda: len(arrived) == 3, what="the three chunks delivered")
    return sent


def test_split_intake_takes_one_stage_per_period_in_order(ros):
    spec, pub, arrived, intake, got, bad = _setup(ros, 1e-3)  # 1 kHz
    assert intake.split
    sent = _publish_three(spec, pub, arrived)
    stages_per_period, periods = [], 0
    while len(got) + len(bad) < 3:
        periods += 1
        assert periods < 5000, "the chunks were never all read"
        before = len(got) + len(bad)
        intake.at_tick()
        assert len(got) + len(bad) == before, "a split intake submitted at the tick"
        did = intake.after_tick()
        stages_per_period.append(did)
        assert len(got) + len(bad) - before <= 1
    # good chunk: read, then submitted (2 stages); malformed: 1 stage (its read)
    assert sum(stages_per_period) == 5
    assert [s for _, s in got] == [s for _, s in sent]
    for (c, _), (ref, _) in zip(got, sent):
        np.testing.assert_array_equal(c, ref)
    assert len(bad) == 1 and "joint_names" in bad[0]
    assert not intake.after_tick()


def test_split_intake_drops_what_a_reset_interrupts(ros):
    spec, pub, arrived, intake, got, bad = _setup(ros, 1e-3)
    _publish_three(spec, pub, arrived)
    wait_for(lambda: intake.at_tick() or intake._raw is not None, what="a chunk taken")
    assert intake.drop() == 1 and intake.drop() == 0
    assert not intake.after_tick() and not got


def test_plain_intake_submits_every_waiting_chunk_at_the_tick(ros):
    spec, pub, arrived, intake, got, bad = _setup(ros, 1.0 / 30.0)
    assert not intake.split
    sent = _publish_three(spec, pub, arrived)
    wait_for(lambda: intake.at_tick() or len(got) + len(bad) == 3, what="the chunks submitted")
    assert [s for _, s in got] == [s for _, s in sent] and len(bad) == 1
    assert not intake.after_tick()

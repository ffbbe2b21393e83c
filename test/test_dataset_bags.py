"""Training episodes from a stack-style bag (rosbag2 + MCAP written with rosbags), read through
vla_contracts.bags like analysis: splits, unclosed splits and truncated files included."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore
from scipy.spatial.transform import Rotation

from vla_contracts import topics
from policy_server.data.bags import BagReadWarning, episodes_from_bag
from policy_server.data.episodes import EpisodeFormatError
from vla_contracts.bags.streams import TopicStream

TS = get_typestore(Stores.ROS2_JAZZY)
M = TS.types
DT_NS = 100_000_000  # 10 Hz chunk rate
TICK_NS = 25_000_000  # 40 Hz control ticks


def _stamp(ns):
    return M["builtin_interfaces/msg/Time"](sec=ns // 10 ** 9, nanosec=ns % 10 ** 9)


def _pose(ns, p, q):
    g = "geometry_msgs/msg/"
    return M[g + "PoseStamped"](
        header=M["std_msgs/msg/Header"](stamp=_stamp(ns), frame_id="base"),
        pose=M[g + "Pose"](position=M[g + "Point"](x=p[0], y=p[1], z=p[2]),
                           orientation=M[g + "Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3])))


def cmd_pose(ns):
    s = ns / 1e9
    p = np.array([0.4 + 0.05 * s, 0.02 * np.sin(s), 0.3])
    q = Rotation.from_euler("xyz", [np.pi, 0.0, 0.2 * s]).as_quat()
    return p, q


def write_stack_bag(path: Path, episodes=((1_000_000_000, 3_000_000_000), (4_000_000_000, 5_500_000_000))):
    """Commands at 40 Hz, measured pose / images at 20 Hz, two episodes with instructions."""
    types = {"pose": "geometry_msgs/msg/PoseStamped", "f": "std_msgs/msg/Float64",
             "s": "std_msgs/msg/String", "img": "sensor_msgs/msg/Image"}
    out = []
    with Writer(path, version=8, storage_plugin=StoragePlugin.MCAP) as w:
        c = {name: w.add_connection(topic, types[kind], typestore=TS) for name, topic, kind in [
            ("cmd", topics.ee_command("arm"), "pose"), ("pose", topics.ee_pose("arm"), "pose"),
            ("gc", topics.gripper_command("arm"), "f"), ("gs", topics.gripper_state("arm"), "f"),
            ("ep", topics.EPISODE, "s"), ("ins", topics.INSTRUCTION, "s"),
            ("img", topics.camera_image("scene"), "img")]}

        def put(ns, key, msg):
            out.append((ns, c[key], TS.serialize_cdr(msg, c[key].msgtype)))

        for n, (t0, t1) in enumerate(episodes):
            put(t0 - 1000, "ins", M[types["s"]](data=f"stack block {n}"))
            put(t0, "ep", M[types["s"]](data=f"start {n}"))
            put(t1 + 1000, "ep", M[types["s"]](data=f"end {n} success stages=1"))
            for ns in range(t0, t1 + 1, TICK_NS):
                p, q = cmd_pose(ns)
                put(ns, "cmd", _pose(ns, p, q))
                put(ns, "gc", M[types["f"]](data=float(ns - t0 > 1e9)))
                if (ns // TICK_NS) % 2 == 0:
                    put(ns + 10, "pose", _pose(ns, p - 0.001, q))
                    put(ns + 10, "gs", M[types["f"]](data=0.5))
                    pix = np.full((8, 8, 3), (ns // DT_NS) % 250, np.uint8)
                    pix[..., 2] = 7
                    put(ns + 20, "img", M[types["img"]](
                        header=M["std_msgs/msg/Header"](stamp=_stamp(ns), frame_id="scene"),
                        height=8, width=8, encoding="rgb8", is_bigendian=0, step=24,
                        data=pix.reshape(-1)))
        out.sort(key=lambda e: e[0])
        for ns, conn, data in out:
            w.write(conn, ns, data)
    return path


def test_bag_is_cut_into_episodes_of_chunk_rate_deltas(tmp_path):
    bag = write_stack_bag(tmp_path / "run")
    eps = episodes_from_bag(bag, ["arm"], ["scene"], dt=0.1)
    assert len(eps) == 2
    e0 = eps[0]
    assert e0.prompt == "stack block 0" and e0.dt == 0.1
    # first grid point is where every stream has data (images start 20 ns in)
    assert e0.length == 21 and e0.images["scene"].shape == (21, 8, 8, 3)
    t0 = e0.meta["start_ns"]
    grid = t0 + DT_NS * np.arange(e0.length)
    # actions are deltas between commanded poses one chunk period apart
    p_prev, q_prev = cmd_pose(int(grid[3]) - (int(grid[3]) % TICK_NS))
    p_next, q_next = cmd_pose(int(grid[4]) - (int(grid[4]) % TICK_NS))
    assert np.allclose(e0.actions[3, :3], p_next - p_prev, atol=1e-9)
    d = Rotation.from_euler("xyz", e0.actions[3, 3:6].astype(float)) * Rotation.from_quat(q_prev)
    assert np.allclose(np.abs(np.dot(d.as_quat(), q_next)), 1.0, atol=1e-6)
    assert np.all(e0.actions[-1, :6] == 0)
    assert e0.actions[0, 6] == 0.0 and e0.actions[-1, 6] == 1.0
    assert np.allclose(e0.state[:, 7], 0.5) and np.allclose(e0.state[:, 2], 0.299, atol=1e-6)
    assert np.all(e0.images["scene"][..., 2] == 7)
    assert eps[1].prompt == "stack block 1" and eps[1].length == 16


def test_bare_mcap_file_reads_the_same(tmp_path):
    bag = write_stack_bag(tmp_path / "run")
    mcap = next(bag.glob("*.mcap"))
    a = episodes_from_bag(bag, ["arm"], ["scene"], 0.1)
    b = episodes_from_bag(mcap, ["arm"], ["scene"], 0.1)
    assert [e.length for e in a] == [e.length for e in b]
    assert np.array_equal(a[1].actions, b[1].actions)


def test_missing_topics_are_named(tmp_path):
    bag = write_stack_bag(tmp_path / "run")
    with pytest.raises(EpisodeFormatError, match=r"/camera/wrist/image_raw.*found"):
        episodes_from_bag(bag, ["arm"], ["scene", "wrist"], 0.1)
    with pytest.raises(EpisodeFormatError, match="neither a .mcap"):
        episodes_from_bag(tmp_path, ["arm"], ["scene"], 0.1)


def _messages(bag: Path) -> list:
    from mcap.reader import make_reader

    with open(next(bag.glob("*.mcap")), "rb") as f:
        return list(make_reader(f).iter_messages())


def _write_mcap(path: Path, msgs: list, keep=lambda t: True, chunk_size: int = 1 << 20) -> Path:
    """Copy the messages with ``keep(log_time)`` into a new MCAP file (small chunks on ask)."""
    from mcap.writer import Writer as McapWriter

    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as f:
        w = McapWriter(f, chunk_size=chunk_size)
        w.start(profile="ros2")
        ids = {}
        for schema, channel, m in msgs:
            if not keep(m.log_time):
                continue
            if channel.topic not in ids:
                sid = w.register_schema(schema.name, schema.encoding, schema.data)
                ids[channel.topic] = w.register_channel(channel.topic, "cdr", sid)
            w.add_message(ids[channel.topic], log_time=m.log_time, publish_time=m.publish_time,
                          data=m.data)
        w.finish()
    return path


def test_split_and_unclosed_split_read_like_one_file(tmp_path):
    """A split bag and its last split left in .open_<k>/ by a killed recorder read as one."""
    bag = write_stack_bag(tmp_path / "run")
    whole = episodes_from_bag(bag, ["arm"], ["scene"], 0.1)
    msgs, cut = _messages(bag), 3_500_000_000  # the split falls between the two episodes
    _write_mcap(tmp_path / "split" / "split_0.mcap", msgs, lambda t: t < cut)
    _write_mcap(tmp_path / "split" / ".open_1" / "split_1.mcap", msgs, lambda t: t >= cut)
    with pytest.warns(BagReadWarning, match="left open"):
        parts = episodes_from_bag(tmp_path / "split", ["arm"], ["scene"], 0.1)
    assert [e.length for e in parts] == [e.length for e in whole]
    for a, b in zip(parts, whole):
        assert np.array_equal(a.actions, b.actions) and np.array_equal(a.state, b.state)
        assert a.prompt == b.prompt and any("left open" in n for n in a.meta["bag_notes"])


def test_truncated_bag_keeps_the_readable_episodes(tmp_path):
    bag = write_stack_bag(tmp_path / "run")
    full = _write_mcap(tmp_path / "full.mcap", _messages(bag), chunk_size=16_384)
    cut = tmp_path / "cut.mcap"
    data = full.read_bytes()
    cut.write_bytes(data[: int(len(data) * 0.8)])  # the first episode is in the first 60 %
    with pytest.warns(BagReadWarning, match="truncated"):
        eps = episodes_from_bag(cut, ["arm"], ["scene"], 0.1)
    whole = episodes_from_bag(full, ["arm"], ["scene"], 0.1)
    assert len(eps) >= 1 and eps[0].length == whole[0].length
    assert np.array_equal(eps[0].actions, whole[0].actions)
    assert any("recovered" in n for n in eps[0].meta["bag_notes"])
    assert "bag_notes" not in whole[0].meta
    cut.write_bytes(data[:2000])  # nothing usable left: the error carries the reader's report
    with pytest.raises(EpisodeFormatError, match=r"no messages on .*truncated"):
        episodes_from_bag(cut, ["arm"], ["scene"], 0.1)


def test_wrong_type_on_a_training_topic_is_named(tmp_path):
    path = tmp_path / "bad"
    with Writer(path, version=8, storage_plugin=StoragePlugin.MCAP) as w:
        c = w.add_connection(topics.ee_command("arm"), "std_msgs/msg/String", typestore=TS)
        w.write(c, 1, TS.serialize_cdr(M["std_msgs/msg/String"](data="x"), "std_msgs/msg/String"))
    with pytest.raises(EpisodeFormatError, match="training expects 'geometry_msgs/msg/PoseStamped'"):
        episodes_from_bag(path, ["arm"], ["scene"], 0.1)


def test_bag_images_are_stored_once_with_their_age(tmp_path):
    """On a grid finer than the camera rate each received image is kept once; every step
    points at the latest image received by then and knows how old it is."""
    bag = write_stack_bag(tmp_path / "run")
    coarse = episodes_from_bag(bag, ["arm"], ["scene"], dt=0.1)[0]
    fine = episodes_from_bag(bag, ["arm"], ["scene"], dt=0.025)[0]  # 40 Hz grid, 20 Hz images
    assert 2 * len(fine.images["scene"]) <= fine.length + 2
    assert np.array_equal(fine.step_frames("scene")[::4], coarse.step_frames("scene")[:len(
        fine.step_frames("scene")[::4])])
    age = fine.frame_age["scene"]
    assert age.min() >= 0 and age.max() < 0.05 and len(np.unique(np.round(age, 4))) == 2


def test_stream_indices_are_the_latest_at_or_before_each_time():
    s = TopicStream([10, 20, 20, 30], ["a", "b", "c", "d"])
    times = [5, 10, 15, 20, 25, 30, 35]
    assert s.indices_at(np.array(times)).tolist() == [-1, 0, 0, 2, 2, 3, 3]
    assert [s.at(t) for t in times] == [None, "a", "a", "c", "c", "d", "d"]

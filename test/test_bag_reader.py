"""vla_contracts.bags without ROS: rosbag2 dirs, bare .mcap, truncation recovery, clear errors."""
from __future__ import annotations

import os
import shutil

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from vla_contracts.bags.cdr_fast import decode_header, decode_pose_stamped
from vla_contracts.bags.reader import read_bag
from vla_contracts.bags.source import BagError, MissingTopicError, UnknownTypeError, iter_raw
from hermite_vla_ros.analysis.analyze import analyze, analyze_bag
from hermite_vla_ros.analysis.bag_synth import seam_stream, write_bag

TS = get_typestore(Stores.ROS2_JAZZY)


@pytest.fixture(scope="module")
def rec():
    return seam_stream(12, 10, 1e-4, 4.0, n_episodes=2, measured_lag=1, image_hz=10.0)


@pytest.fixture(scope="module")
def bag_dir(tmp_path_factory, rec):
    return write_bag(tmp_path_factory.mktemp("b") / "run", rec)


def test_dir_and_bare_mcap_read_the_same(tmp_path, rec, bag_dir):
    bare = write_bag(tmp_path / "run.mcap", rec, bare_mcap=True)
    assert bare.is_file() and bare.suffix == ".mcap"
    a, b = read_bag(bag_dir, chunks=True), read_bag(bare, chunks=True)
    for d in (a, b):
        np.testing.assert_array_equal(d.command.stamp_ns, rec.tick_ns)
        np.testing.assert_allclose(d.command.pos, rec.cmd_pos, atol=0)
        np.testing.assert_array_equal(d.seam_stamp_ns, rec.seam_ns)
        np.testing.assert_allclose(d.measured.pos, rec.meas_pos)
        assert [e[1] for e in d.episodes] == ["start 0", "end 0 success stages=1", "start 1",
                                              "end 1 success stages=1"]
        assert len(d.chunks) == 12 and d.chunks[0].actions.shape == (20, 7)
        assert d.chunks[0].joint_names[0] == "arm_dx" and d.chunks[0].step_ns == rec.dt_ns
        assert d.strategy_events and d.strategy_events[0][1] == "none"
        assert not d.notes.truncated
    assert a.command.frame_id == "base"
    assert "/camera/wrist/image_raw" in a.topics  # present, but never decoded


def test_fast_cdr_matches_generic_decoder(bag_dir):
    n = 0
    for raw in iter_raw(bag_dir, ["/arm/ee_command", "/executor/seam"]):
        m = raw.decode(raw.data)
        if raw.msgtype.endswith("PoseStamped"):
            stamp, frame, vals = decode_pose_stamped(raw.data)
            p, q = m.pose.position, m.pose.orientation
            assert vals == (p.x, p.y, p.z, q.x, q.y, q.z, q.w)
        else:
            stamp, frame = decode_header(raw.data)
            assert frame == m.frame_id
            m = m  # header itself
        hdr = m.header if hasattr(m, "header") else m
        assert stamp == hdr.stamp.sec * 1_000_000_000 + hdr.stamp.nanosec
        n += 1
    assert n == 120 + 12  # 12 chunks, each takeover (the first too) is a seam
    assert decode_pose_stamped(b"\x00\x00\x00\x00" + bytes(80)) is None  # big-endian -> generic


def test_truncated_file_recovers_what_is_readable(tmp_path):
    rec = seam_stream(150, 20, 1e-4, 4.0, image_hz=30.0)  # ~3000 ticks, several MCAP chunks
    full = write_bag(tmp_path / "full.mcap", rec, bare_mcap=True)
    cut = tmp_path / "cut.mcap"
    size = os.path.getsize(full)
    with open(full, "rb") as src, open(cut, "wb") as dst:
        dst.write(src.read(int(size * 0.6)))
    d = read_bag(cut)
    assert d.notes.truncated
    assert 0 < len(d.command) < len(rec.tick_ns)
    np.testing.assert_allclose(d.command.pos, rec.cmd_pos[:len(d.command)])
    assert any("recovered" in n and "truncated" in n for n in d.notes.messages)
    m = analyze(d).metrics
    assert m["truncated"] and m["n_steps"] == len(d.command)
    assert m["rho"] == pytest.approx(4.0, rel=1e-6)


def test_missing_topics_and_wrong_arm_are_named(tmp_path, bag_dir):
    with pytest.raises(MissingTopicError, match=r"arms in this bag: \['arm'\]"):
        read_bag(bag_dir, "left")
    path = tmp_path / "nocmd"
    with Writer(path, version=8, storage_plugin=StoragePlugin.MCAP) as w:
        c = w.add_connection("/chatter", "std_msgs/msg/String", typestore=TS)
        w.write(c, 1, TS.serialize_cdr(TS.types["std_msgs/msg/String"](data="hi"),
                                       "std_msgs/msg/String"))
    with pytest.raises(MissingTopicError, match=r"no /<arm>/ee_command.*'/chatter'"):
        read_bag(path)
    with pytest.raises(MissingTopicError, match="/action_chunk"):
        seam_only = tmp_path / "seam_only"
        r = seam_stream(3, 10, 1e-4, 2.0)
        r.chunks = []
        write_bag(seam_only, r)
        read_bag(seam_only, chunks=True)


def test_unknown_type_on_contract_topic(tmp_path):
    path = tmp_path / "badtype"
    with Writer(path, version=8, storage_plugin=StoragePlugin.MCAP) as w:
        c = w.add_connection("/arm/ee_command", "std_msgs/msg/String", typestore=TS)
        w.write(c, 1, TS.serialize_cdr(TS.types["std_msgs/msg/String"](data="x"),
                                       "std_msgs/msg/String"))
    with pytest.raises(UnknownTypeError, match="expects 'geometry_msgs/msg/PoseStamped'"):
        read_bag(path)


def _fake_mcap(d):
    (d / "fake.mcap").write_text("hello")
    return d / "fake.mcap"


def _sqlite_dir(d):
    (d / "x.db3").write_bytes(b"")
    return d


def _text_file(d):
    (d / "notes.txt").write_text("x")
    return d / "notes.txt"


@pytest.mark.parametrize("make, match", [
    (lambda d: d / "nope", "not found"),
    (_fake_mcap, "not an MCAP file"),
    (_sqlite_dir, "sqlite3"),
    (_text_file, "not a .mcap file"),
    (lambda d: d, "neither a .mcap file nor a rosbag2 directory"),
])
def test_not_a_bag(tmp_path, make, match):
    with pytest.raises(BagError, match=match):
        read_bag(make(tmp_path))


def test_split_bag_directory_without_metadata(tmp_path, rec):
    a = seam_stream(6, 10, 1e-4, 3.0)
    b = seam_stream(6, 10, 1e-4, 3.0, start_ns=a.tick_ns[-1] + a.dt_ns)
    d = tmp_path / "split"
    d.mkdir()
    write_bag(d / "run_0.mcap", a, bare_mcap=True)
    write_bag(d / "run_1.mcap", b, bare_mcap=True)
    data = read_bag(d)
    assert len(data.command) == 120 and len(data.notes.files) == 2


def test_episode_events_split_and_bad_events_noted(tmp_path):
    r = seam_stream(12, 10, 1e-4, 3.0, n_episodes=3)
    r.episodes.append((r.episodes[-1][0] + 1, "reboot now"))
    m = analyze_bag(write_bag(tmp_path / "ep", r)).metrics
    assert [e["index"] for e in m["episodes"]] == [0, 1, 2]
    assert all(e["outcome"] == "success" and e["stages"] == 1 for e in m["episodes"])
    assert any("reboot now" in n for n in m["notes"])
    assert sum(e["n_steps"] for e in m["episodes"]) == m["n_steps"] == 120
    shutil.rmtree(tmp_path / "ep")


def test_reads_the_stack_recorders_split_bag_including_an_unclosed_split(tmp_path):
    """Bags written by the recorder core (SplitBagWriter, raw CDR) - also after a crash."""
    from hermite_vla_ros.recorder.bag_writer import SplitBagWriter

    r = seam_stream(30, 10, 1e-4, 3.0)
    ps = "geometry_msgs/msg/PoseStamped"
    w = SplitBagWriter(tmp_path / "rec", split_duration_ns=4_000_000_000, chunk_bytes=4096)
    w.add_topic("/arm/ee_command", ps)
    w.add_topic("/executor/seam", "std_msgs/msg/Header")
    from hermite_vla_ros.analysis.bag_synth import _header, _pose_stamped

    seams = set(int(s) for s in r.seam_ns)
    for ns, p in zip(r.tick_ns, r.cmd_pos):
        w.write("/arm/ee_command", int(ns), TS.serialize_cdr(
            _pose_stamped(int(ns), p, np.array([0, 0, 0, 1.0])), ps))
        if int(ns) in seams:
            w.write("/executor/seam", int(ns), TS.serialize_cdr(_header(int(ns)),
                                                                "std_msgs/msg/Header"))
    w.flush()  # no close(): the recorder was killed; the last split stays in .open_<k>/
    assert list((tmp_path / "rec").glob(".open_*/*.mcap"))
    d = read_bag(tmp_path / "rec")
    assert len(d.notes.files) >= 3
    assert any("left open" in n for n in d.notes.messages)
    np.testing.assert_array_equal(d.command.stamp_ns, r.tick_ns)
    assert analyze(d).metrics["rho"] == pytest.approx(3.0, rel=1e-6)


def test_unparseable_schema_is_an_unknown_type_not_a_truncation(tmp_path):
    from mcap.writer import Writer as McapWriter

    path = tmp_path / "weird.mcap"
    with open(path, "wb") as f:
        w = McapWriter(f)
        w.start(profile="ros2")
        sid = w.register_schema("geometry_msgs/msg/PoseStamped", "ros2msg", b"this is not msg {")
        cid = w.register_channel("/arm/ee_command", "cdr", sid)
        w.add_message(cid, log_time=1, publish_time=1, data=b"\x00\x01\x00\x00" + bytes(80))
        w.finish()
    with pytest.raises(UnknownTypeError, match="/arm/ee_command"):
        read_bag(path)


def test_repeated_command_stamps_are_collapsed_and_noted(tmp_path):
    r = seam_stream(5, 10, 1e-4, 2.0)
    r.tick_ns = np.concatenate([r.tick_ns[:20], r.tick_ns[19:20], r.tick_ns[20:]])
    r.cmd_pos = np.concatenate([r.cmd_pos[:20], r.cmd_pos[19:20], r.cmd_pos[20:]])
    d = read_bag(write_bag(tmp_path / "dup", r))
    assert len(d.command) == 50 and np.all(np.diff(d.command.stamp_ns) > 0)
    assert any("repeat an earlier stamp" in n for n in d.notes.messages)

"""Recorder core (no ROS): split rosbag2 MCAP directories read back by mcap_ros2 and rosbags,
bounded memory, flush-before-crash, clear errors."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.stream_reader import StreamReader
from mcap.records import Message as McapMessage
from mcap_ros2.reader import read_ros2_messages
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from hermite_vla_ros.recorder.bag_writer import BagWriteError, SplitBagWriter
from hermite_vla_ros.recorder.threaded import ThreadedRecorder

TS = get_typestore(Stores.ROS2_JAZZY)
Header = TS.types["std_msgs/msg/Header"]
Time = TS.types["builtin_interfaces/msg/Time"]
Image = TS.types["sensor_msgs/msg/Image"]
Float64 = TS.types["std_msgs/msg/Float64"]


def header_cdr(i: int) -> bytes:
    return bytes(TS.serialize_cdr(Header(stamp=Time(sec=i, nanosec=7), frame_id=f"f{i}"),
                                  "std_msgs/msg/Header"))


def image_cdr(i: int, side: int = 32) -> bytes:
    data = np.full(side * side * 3, i % 256, dtype=np.uint8)
    msg = Image(header=Header(stamp=Time(sec=i, nanosec=0), frame_id="cam"), height=side,
                width=side, encoding="rgb8", is_bigendian=0, step=side * 3, data=data)
    return bytes(TS.serialize_cdr(msg, "sensor_msgs/msg/Image"))


def read_both(bag: Path) -> tuple[dict[str, list], dict[str, list]]:
    """Return topic -> decoded messages via mcap_ros2 (every file) and via rosbags."""
    by_mcap: dict[str, list] = {}
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    for rel in meta["relative_file_paths"]:
        for m in read_ros2_messages(str(bag / rel)):
            by_mcap.setdefault(m.channel.topic, []).append(m.ros_msg)
    by_rosbags: dict[str, list] = {}
    with AnyReader([bag], default_typestore=TS) as reader:
        for conn, _, raw in reader.messages():
            by_rosbags.setdefault(conn.topic, []).append(reader.deserialize(raw, conn.msgtype))
    return by_mcap, by_rosbags


def test_split_by_size_and_time_reads_back_with_both_readers(tmp_path):
    bag = tmp_path / "run"
    w = SplitBagWriter(bag, split_bytes=40_000, split_duration_ns=0, chunk_bytes=8_000)
    w.add_topic("/executor/seam", "std_msgs/Header")
    w.add_topic("/camera/scene/image_raw", "sensor_msgs/msg/Image")
    for i in range(30):
        w.write("/executor/seam", i * 10_000_000, header_cdr(i))
        w.write("/camera/scene/image_raw", i * 10_000_000 + 1, image_cdr(i))
    w.close()
    files = sorted(p.name for p in bag.glob("*.mcap"))
    assert len(files) >= 3, files  # 30 images x 3 KiB over 40 kB splits
    assert not list(bag.glob(".open_*"))
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 8 and meta["storage_identifier"] == "mcap"
    assert sorted(meta["relative_file_paths"]) == files
    assert meta["message_count"] == 60
    counts = {t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]}
    assert counts == {"/executor/seam": 30, "/camera/scene/image_raw": 30}
    by_mcap, by_rosbags = read_both(bag)
    for decoded in (by_mcap, by_rosbags):
        assert [m.stamp.sec for m in decoded["/executor/seam"]] == list(range(30))
        assert [m.frame_id for m in decoded["/executor/seam"]][:2] == ["f0", "f1"]
        imgs = decoded["/camera/scene/image_raw"]
        assert [int(m.data[0]) for m in imgs] == list(range(30))
        assert imgs[5].width == 32 and imgs[5].encoding == "rgb8"


def test_split_by_message_time(tmp_path):
    w = SplitBagWriter(tmp_path / "b", split_duration_ns=1_000_000_000)
    w.add_topic("/x", "std_msgs/msg/Float64")
    for i in range(25):  # 0.2 s apart -> 5 messages per 1 s file
        w.write("/x", i * 200_000_000, bytes(TS.serialize_cdr(Float64(data=float(i)), "std_msgs/msg/Float64")))
    w.close()
    assert len(list((tmp_path / "b").glob("*.mcap"))) == 5
    by_mcap, by_rosbags = read_both(tmp_path / "b")
    assert [m.data for m in by_rosbags["/x"]] == [float(i) for i in range(25)]
    assert sorted(m.data for m in by_mcap["/x"]) == [float(i) for i in range(25)]


def test_flush_puts_data_on_disk_before_close(tmp_path):
    """A crash after flush() loses nothing flushed: the open file's records are readable."""
    w = SplitBagWriter(tmp_path / "b", chunk_bytes=1 << 30)  # chunks only on flush
    w.add_topic("/executor/seam", "std_msgs/msg/Header")
    for i in range(10):
        w.write("/executor/seam", i, header_cdr(i))
    w.flush()
    open_file = next((tmp_path / "b").glob(".open_0/*.mcap"))
    with open(open_file, "rb") as f:  # reads the bytes on disk, as after a crash
        records = list(_records_until_eof(f))
    assert sum(isinstance(r, McapMessage) for r in records) == 10
    w.close()


def _records_until_eof(f):
    try:
        yield from StreamReader(f, emit_chunks=False).records
    except Exception:  # noqa: BLE001 - a file without footer ends mid-stream, by design
        return


def test_errors_name_what_is_wrong(tmp_path):
    w = SplitBagWriter(tmp_path / "b")
    with pytest.raises(BagWriteError, match="known std_msgs types"):
        w.add_topic("/y", "std_msgs/msg/NoSuchType")
    w.add_topic("/x", "std_msgs/msg/Float64")
    with pytest.raises(BagWriteError, match="recorded as std_msgs/msg/Float64"):
        w.add_topic("/x", "std_msgs/msg/String")
    with pytest.raises(BagWriteError, match="not registered"):
        w.write("/z", 0, b"")
    w.close()
    with pytest.raises(BagWriteError, match="exists already"):
        SplitBagWriter(tmp_path / "b")


def test_threaded_recorder_is_bounded_and_drains(tmp_path):
    rec = ThreadedRecorder(SplitBagWriter(tmp_path / "b"), max_queue_bytes=10_000, flush_interval_s=0.05)
    rec.add_topic("/camera/scene/image_raw", "sensor_msgs/msg/Image")
    big = image_cdr(1, side=64)  # ~12 KiB: never fits a 10 kB queue
    assert rec.put("/camera/scene/image_raw", 1, big) is False
    small = image_cdr(2, side=16)
    accepted = sum(rec.put("/camera/scene/image_raw", i, small) for i in range(50))
    rec.close()
    assert rec.dropped["/camera/scene/image_raw"] == 1 + (50 - accepted)
    assert rec.received["/camera/scene/image_raw"] == 51
    _, by_rosbags = read_both(tmp_path / "b")
    assert len(by_rosbags["/camera/scene/image_raw"]) == accepted
    assert rec.queued_bytes == 0


def test_threaded_recorder_surfaces_writer_errors(tmp_path):
    rec = ThreadedRecorder(SplitBagWriter(tmp_path / "b"), flush_interval_s=0.05)
    rec.put("/never_registered", 0, b"\x00\x01")
    with pytest.raises(BagWriteError, match="not registered"):
        rec.close()

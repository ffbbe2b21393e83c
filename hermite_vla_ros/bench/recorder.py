"""Recorder throughput and drops: two 224x224 cameras at 30 Hz plus every other stack topic.

The recorder's own core (:class:`~hermite_vla_ros.recorder.threaded.ThreadedRecorder` in front
of the MCAP :class:`~hermite_vla_ros.recorder.bag_writer.SplitBagWriter`, the node's
``max_queue_mb`` default) is fed CDR-serialised messages (``rclpy.serialization``) of every
topic of :func:`~hermite_vla_ros.recorder.topic_table.stack_topics` plus the cameras:
1. *at the stack's rates* for ``seconds`` (cameras 30 Hz, proprioception and commands at the
   control rate, diagnostics 10 Hz): messages received, dropped, and the queue drained;
2. *as fast as it takes them*: the sustained throughput (MB/s and messages/s until the last
   one is on disk), which bounds how many cameras the recorder could keep up with.
The subscriptions' own cost (rclpy taking the messages) is not in these figures.
"""
from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Any

from hermite_vla_ros.bench.common import Figure, at_most


def _payloads(arms: tuple[str, ...], size: int) -> list[tuple[str, str, bytes, float]]:
    """(topic, msgtype, serialised bytes, rate Hz) of every recorded stream."""
    import array
    import importlib

    import numpy as np
    from rclpy.serialization import serialize_message

    from hermite_vla_ros.recorder.topic_table import stack_topics
    from vla_contracts import topics as T

    rates = {T.DIAGNOSTICS: 10.0, T.EPISODE: 0.1, T.INSTRUCTION: 0.1, T.TASK_STATUS: 1.0,
             T.CHUNK_REQUEST: 1.5, T.ACTION_CHUNK: 1.5, T.SEAM: 1.5, T.CLOCK: 30.0}
    out = []
    for topic, msgtype in stack_topics(arms).items():
        pkg, _, name = msgtype.split("/")
        msg = getattr(importlib.import_module(f"{pkg}.msg"), name)()
        if msgtype.endswith("JointTrajectory"):
            from trajectory_msgs.msg import JointTrajectoryPoint

            msg.joint_names = [f"j{i}" for i in range(8)]
            msg.points = [JointTrajectoryPoint(positions=[0.1] * 8) for _ in range(50)]
        out.append((topic, msgtype, serialize_message(msg), rates.get(topic, 30.0)))
    from sensor_msgs.msg import Image

    rgb = np.random.default_rng(0).integers(0, 256, (size, size, 3), dtype=np.uint8)
    for cam in ("scene", "wrist"):
        img = Image(height=size, width=size, encoding="rgb8", step=size * 3)
        img.data = array.array("B", rgb.tobytes())
        out.append((T.camera_image(cam), "sensor_msgs/msg/Image", serialize_message(img), 30.0))
    return out


def _recorder(path: Path, streams, max_queue_mb: float):
    from hermite_vla_ros.recorder.bag_writer import SplitBagWriter
    from hermite_vla_ros.recorder.threaded import ThreadedRecorder

    rec = ThreadedRecorder(SplitBagWriter(path), int(max_queue_mb * (1 << 20)))
    for topic, msgtype, _, _ in streams:
        rec.add_topic(topic, msgtype)
    return rec


def measure(seconds: float = 5.0, burst_messages: int = 3000, size: int = 224,
            arms: tuple[str, ...] = ("arm",), max_queue_mb: float = 256.0
            ) -> tuple[dict[str, Any], list[Figure]]:
    """Real-rate drops and burst throughput; (raw, figures)."""
    streams = _payloads(arms, size)
    with tempfile.TemporaryDirectory(prefix="hvr_bench_rec_") as tmp:
        rec = _recorder(Path(tmp) / "rate", streams, max_queue_mb)
        t0 = time.perf_counter()
        due = {s[0]: 0.0 for s in streams}
        sent = 0
        while (now := time.perf_counter() - t0) < seconds:
            for topic, _, data, hz in streams:
                if now >= due[topic]:
                    rec.put(topic, int((t0 + now) * 1e9), data)
                    due[topic] += 1.0 / hz
                    sent += 1
            time.sleep(0.001)
        t_close = time.perf_counter()
        rec.close()
        drain_s = time.perf_counter() - t_close
        dropped = sum(rec.dropped.values())
        mb_rate = sum(len(d) * hz for _, _, d, hz in streams) / 1e6
        rec2 = _recorder(Path(tmp) / "burst", streams, max_queue_mb)
        n_bytes = 0
        t0 = time.perf_counter()
        for i in range(burst_messages):
            topic, _, data, _ = streams[i % len(streams)]
            while not rec2.put(topic, i, data):  # queue full: wait for the writer
                time.sleep(0.0005)
            n_bytes += len(data)
        rec2.close()
        burst_s = time.perf_counter() - t0
    raw = {"seconds": seconds, "sent": sent, "dropped": dropped, "drain_s": drain_s,
           "stream_mb_per_s": mb_rate, "burst_messages": burst_messages,
           "burst_mb": n_bytes / 1e6, "burst_s": burst_s, "topics": len(streams)}
    figs = [
        Figure("recorder", "drops at stack rates", float(dropped), "messages", "", "0",
               at_most(dropped, 0), f"{sent} messages in {seconds:g} s over {len(streams)} "
               f"topics ({mb_rate:.1f} MB/s)"),
        Figure("recorder", "stop: queue drained + bag closed", drain_s * 1e3, "ms"),
        Figure("recorder", "sustained throughput", n_bytes / 1e6 / burst_s, "MB/s",
               f"needed: {mb_rate:.1f} MB/s", note=f"{burst_messages / burst_s:.0f} msg/s"),
    ]
    return raw, figs

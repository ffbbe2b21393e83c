"""``recorder_node``: records the stack's topics into a rosbag2 MCAP directory.

Thin shell around :class:`hermite_vla_ros.recorder.threaded.ThreadedRecorder`: the fixed
stack topics (docs/design.md table) are subscribed at start, before their publishers exist, so
nothing is missed; a steady-clock timer scans the graph for the other recorded topics
(cameras, ``recorder.*`` parameters) and subscribes to each with ``raw=True`` (the exact CDR
bytes go to the bag) and a QoS compatible with its publishers;
callbacks only enqueue (never block). Receive times come from the node clock (sim time under
``use_sim_time``). Status (received / written / dropped per topic) goes to ``/diagnostics``
every second; the final per-topic counts are printed as one JSON line on exit.

Parameters: the platform YAML (``--ros-args --params-file config/<platform>.yaml``) plus
``bag_path`` (string, bag directory to create; default ``<recorder.bag_dir>/<UTC time>``).
"""
from __future__ import annotations

import importlib
import json
import sys
import time
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from vla_contracts import topics as T
from hermite_vla_ros.nodes.node_main import run_node
from hermite_vla_ros.node_params import NODE_SCHEMAS
from hermite_vla_ros.nodes.param_descriptors import declare_node_parameters
from hermite_vla_ros.messages import diagnostics_msg
from hermite_vla_ros.recorder.bag_writer import BagWriteError, SplitBagWriter
from hermite_vla_ros.recorder.threaded import ThreadedRecorder
from hermite_vla_ros.recorder.topic_table import stack_topics, wanted


def get_message(msgtype: str) -> type:
    """``pkg/msg/Name`` -> the generated Python message class.

    Raises:
        ValueError: the name is not ``pkg/msg/Name`` or the package/type is not installed.
    """
    parts = msgtype.split("/")
    if len(parts) != 3 or parts[1] != "msg":
        raise ValueError(f"message type {msgtype!r}: expected 'package/msg/Name'")
    try:
        return getattr(importlib.import_module(f"{parts[0]}.msg"), parts[2])
    except (ImportError, AttributeError) as exc:
        raise ValueError(f"message type {msgtype!r} is not installed: {exc}") from None


class RecorderNode(Node):
    """Subscribes to every recorded topic as it appears and feeds the bag writer."""

    def __init__(self, **kwargs) -> None:
        super().__init__("recorder_node", **kwargs)
        self.cfg, flat = declare_node_parameters(self, NODE_SCHEMAS["recorder_node"])
        rc = self.cfg.recorder
        bag = flat.get("bag_path") or str(Path(rc.bag_dir) / time.strftime("run_%Y%m%d_%H%M%S", time.gmtime()))
        writer = SplitBagWriter(bag, split_bytes=int(rc.split_size_mb * (1 << 20)),
                                split_duration_ns=int(rc.split_duration_s * 1e9),
                                chunk_bytes=rc.chunk_size_kb * 1024)
        self.recorder = ThreadedRecorder(writer, max_queue_bytes=int(rc.max_queue_mb * (1 << 20)),
                                         flush_interval_s=rc.flush_interval_s)
        self._subs: dict[str, object] = {}
        self._diag = self.create_publisher(DiagnosticArray, T.DIAGNOSTICS, 10)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(rc.discovery_period_s, self._discover, clock=steady)
        self.create_timer(1.0, self._publish_status, clock=steady)
        self.get_logger().info(f"recording to {bag}")
        # the fixed stack topics are subscribed now (reliable), before their publishers exist,
        # so nothing they publish is missed; a best-effort publisher gets a matching
        # subscription once it appears (``_verify``)
        self._unverified: set[str] = set()
        for topic, msgtype in stack_topics(self.cfg.chunk.arms).items():
            if wanted(topic, rc.topics, self.cfg.chunk.arms, rc.all_topics):
                self._subscribe(topic, msgtype, QoSProfile(depth=rc.qos_depth))
                self._unverified.add(topic)
        self._discover()

    def _subscribe(self, topic: str, msgtype: str, qos: QoSProfile) -> None:
        try:
            msg_class = get_message(msgtype)
            self.recorder.add_topic(topic, msgtype)
        except (ValueError, BagWriteError) as exc:  # not recordable: say so once, skip it
            self.get_logger().error(f"not recording {topic}: {exc}")
            self._subs[topic] = None
            return
        self._subs[topic] = self.create_subscription(
            msg_class, topic, self._callback_for(topic), qos, raw=True
        )
        self.get_logger().info(f"recording {topic} [{msgtype}]")

    def _verify(self) -> None:
        for topic in list(self._unverified):
            pubs = self.get_publishers_info_by_topic(topic)
            if not pubs:
                continue
            self._unverified.discard(topic)
            if any(p.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT for p in pubs):
                self.destroy_subscription(self._subs[topic])
                qos = QoSProfile(depth=self.cfg.recorder.qos_depth,
                                 reliability=ReliabilityPolicy.BEST_EFFORT)
                self._subs[topic] = self.create_subscription(
                    get_message(self.recorder.writer.topics[topic]), topic,
                    self._callback_for(topic), qos, raw=True)
                self.get_logger().info(f"{topic}: best-effort publisher, subscription now best-effort")

    def _discover(self) -> None:
        rc = self.cfg.recorder
        self._verify()
        for topic, types in self.get_topic_names_and_types():
            if topic in self._subs or not wanted(topic, rc.topics, self.cfg.chunk.arms, rc.all_topics):
                continue
            pubs = self.get_publishers_info_by_topic(topic)
            if not pubs:
                continue  # only subscribers so far: type and QoS unknown until a publisher appears
            msgtype = types[0]
            qos = QoSProfile(depth=rc.qos_depth)
            if any(p.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT for p in pubs):
                qos.reliability = ReliabilityPolicy.BEST_EFFORT
            if all(p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in pubs):
                qos.durability = DurabilityPolicy.TRANSIENT_LOCAL
            self._subscribe(topic, msgtype, qos)

    def _callback_for(self, topic: str):
        clock = self.get_clock()
        put = self.recorder.put

        def callback(data: bytes) -> None:
            put(topic, clock.now().nanoseconds, data)

        return callback

    def counts(self) -> dict[str, dict[str, int]]:
        """Per topic: messages received, and dropped for lack of queue space."""
        r = self.recorder
        return {t: {"received": r.received[t], "dropped": r.dropped[t]}
                for t, sub in self._subs.items() if sub is not None}

    def _publish_status(self) -> None:
        r = self.recorder
        dropped = sum(r.dropped.values())
        if r.error is not None:
            level, message = "error", f"bag writer failed: {r.error}"
        elif dropped:
            level, message = "warn", f"{dropped} messages dropped (queue full)"
        else:
            level, message = "ok", f"recording {len(self._subs)} topics"
        values = [("queued_bytes", r.queued_bytes)] + [
            (f"{t} received/dropped", f"{r.received[t]}/{r.dropped[t]}")
            for t, sub in sorted(self._subs.items()) if sub is not None
        ]
        self._diag.publish(diagnostics_msg("recorder_node", level, message, str(r.path), values,
                                           self.get_clock().now().to_msg()))

    def close(self) -> Path:
        """Stop taking messages, drain the queue, close the bag; returns its path."""
        for sub in self._subs.values():
            if sub is not None:
                self.destroy_subscription(sub)
        return self.recorder.close()


def _finish(node: RecorderNode) -> int:
    """Close the bag and print the per-topic counts; 1 when the bag is incomplete."""
    counts = node.counts()
    code = 0
    try:
        path = node.close()
    except RuntimeError as exc:  # BagWriteError: the bag is incomplete, say so
        print(f"recorder_node: {exc}", file=sys.stderr, flush=True)
        path, code = node.recorder.path, 1
    print("RECORDER_SUMMARY " + json.dumps({"bag": str(path), "topics": counts}), flush=True)
    return code


def main(args: list[str] | None = None) -> int:
    return run_node(RecorderNode, args, name="recorder_node", finish=_finish)


if __name__ == "__main__":
    sys.exit(main())

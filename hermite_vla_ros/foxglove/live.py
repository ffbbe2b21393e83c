"""A Foxglove WebSocket server (``foxglove-sdk``) with one channel per stack topic.

:class:`LiveView` owns the server and its channels; the bridge node feeds it the ROS messages
it receives (``on_<kind>(topic, msg)``). Channel topics are the ROS topic names, so the layout
in ``config/foxglove_layout.json`` works on a live run and on a recorded bag alike; the
planned path of each chunk is added as ``/foxglove/planned_path`` (SceneUpdate, 3D panel) and
``/foxglove/planned_poses/<arm>`` (PosesInFrame), warnings and errors from ``/diagnostics``
and the ``/episode`` / ``/instruction`` events as ``/foxglove/log`` (Log panel).
A message is converted only while some client subscribes to its channel.

Clients of either protocol name connect on :attr:`LiveView.port`: ``foxglove.sdk.v1`` (Foxglove
and foxglove_bridge since the SDK) and ``foxglove.websocket.v1`` (``@foxglove/ws-protocol``,
Lichtblick, older Foxglove), through :class:`~hermite_vla_ros.foxglove.subprotocols.SubprotocolFront`
in front of the SDK server.
"""
from __future__ import annotations

import json
import threading
from collections import deque

import foxglove
import numpy as np
from foxglove.channels import (LogChannel, PoseInFrameChannel, PosesInFrameChannel,
                               RawImageChannel, SceneUpdateChannel)

from hermite_vla_ros.foxglove import convert as C
from hermite_vla_ros.foxglove.subprotocols import SubprotocolFront
from vla_contracts import topics as T
from vla_contracts.chunk_spec import ChunkSpec

PLANNED_PATH = "/foxglove/planned_path"
LOG = "/foxglove/log"
ANCHOR_HISTORY = 512
"""Commanded poses kept per arm to find a chunk's anchor (ticks; > 10 s at 30 Hz)."""

_HEADER_SCHEMA = {"type": "object", "properties": {
    "stamp": {"type": "object", "properties": {"sec": {"type": "integer"},
                                               "nanosec": {"type": "integer"}}},
    "frame_id": {"type": "string"}}}
_FLOAT_SCHEMA = {"type": "object", "properties": {"data": {"type": "number"}}}
_STRING_SCHEMA = {"type": "object", "properties": {"data": {"type": "string"}}}
_DIAG_SCHEMA = {"type": "object", "properties": {"header": _HEADER_SCHEMA, "status": {
    "type": "array", "items": {"type": "object", "properties": {
        "level": {"type": "integer"}, "name": {"type": "string"}, "message": {"type": "string"},
        "hardware_id": {"type": "string"}, "values": {"type": "array", "items": {
            "type": "object", "properties": {"key": {"type": "string"},
                                             "value": {"type": "string"}}}}}}}}}


def _json_channel(ctx: foxglove.Context, topic: str, schema: dict, name: str) -> foxglove.Channel:
    return foxglove.Channel(topic, schema=foxglove.Schema(
        name=name, encoding="jsonschema", data=json.dumps(schema).encode()),
        message_encoding="json", context=ctx)


class LiveView:
    """The stack's topics served to Foxglove clients.

    Args:
        spec: chunk layout (arms, frame of the deltas).
        host: interface to bind (127.0.0.1 unless the view must be reached from elsewhere).
        port: TCP port (0 = any free port; :attr:`port` tells which).
        image_topics: camera topics whose RawImage channels exist from the start (advertised
            to every client as it connects); another camera's channel is made on its first
            image. A channel made while a client is connected can miss that client's
            immediate subscribe (foxglove-sdk logs "attempted to subscribe to unknown
            channel" and the client gets nothing), so the known cameras are made up front.
    """

    def __init__(self, spec: ChunkSpec, host: str = "127.0.0.1", port: int = 8765,
                 image_topics: tuple[str, ...] = ()) -> None:
        self.spec = spec
        self.ctx = foxglove.Context()
        self._lock = threading.Lock()
        self._anchors = {arm: deque(maxlen=ANCHOR_HISTORY) for arm in spec.arms}
        self.poses: dict[str, PoseInFrameChannel] = {}
        for arm in spec.arms:
            for topic in (T.ee_command(arm), T.ee_pose(arm)):
                self.poses[topic] = PoseInFrameChannel(topic, context=self.ctx)
        self.floats = {t: _json_channel(self.ctx, t, _FLOAT_SCHEMA, "std_msgs/msg/Float64")
                       for arm in spec.arms for t in (T.gripper_command(arm), T.gripper_state(arm))}
        self.headers = {t: _json_channel(self.ctx, t, _HEADER_SCHEMA, "std_msgs/msg/Header")
                        for t in (T.SEAM, T.CHUNK_REQUEST)}
        self.strings = {t: _json_channel(self.ctx, t, _STRING_SCHEMA, "std_msgs/msg/String")
                        for t in (T.EPISODE, T.INSTRUCTION, T.TASK_STATUS)}
        self.diagnostics = _json_channel(self.ctx, T.DIAGNOSTICS, _DIAG_SCHEMA,
                                         "diagnostic_msgs/msg/DiagnosticArray")
        self.path = SceneUpdateChannel(PLANNED_PATH, context=self.ctx)
        self.planned = {arm: PosesInFrameChannel(f"/foxglove/planned_poses/{arm}", context=self.ctx)
                        for arm in spec.arms}
        self.log = LogChannel(LOG, context=self.ctx)
        self.images: dict[str, RawImageChannel] = {
            t: RawImageChannel(t, context=self.ctx) for t in dict.fromkeys(image_topics)}
        # the SDK server on a private loopback port; clients of both names reach it through
        # the front on host:port
        self.server = foxglove.start_server(name="hermite_vla_ros", host="127.0.0.1", port=0,
                                            context=self.ctx)
        try:
            self.front = SubprotocolFront(int(self.server.port), host=host, port=port)
        except OSError:
            self.server.stop()
            raise
        self.counts: dict[str, int] = {}

    @property
    def port(self) -> int:
        """The TCP port clients connect to (either protocol name)."""
        return self.front.port

    def _count(self, topic: str) -> None:
        self.counts[topic] = self.counts.get(topic, 0) + 1

    def on_pose(self, topic: str, msg) -> None:
        """``/<arm>/ee_command`` or ``/<arm>/ee_pose`` (PoseStamped); commands are also kept
        as the anchors of the planned path."""
        ns = C.stamp_ns(msg.header.stamp)
        for arm in self.spec.arms:
            if topic == T.ee_command(arm):
                with self._lock:
                    self._anchors[arm].append((ns,) + C.pose_arrays(msg))
        ch = self.poses[topic]
        if ch.has_sinks():
            ch.log(C.pose_in_frame(msg), log_time=ns)
            self._count(topic)

    def on_float(self, topic: str, msg, ns: int) -> None:
        """``/<arm>/gripper_command`` / ``gripper_state`` (Float64, no header: ``ns`` = receipt)."""
        self.floats[topic].log(C.data_json(msg), log_time=ns)
        self._count(topic)

    def on_header(self, topic: str, msg) -> None:
        """``/executor/seam`` / ``/executor/chunk_request`` (Header)."""
        self.headers[topic].log(C.header_json(msg), log_time=C.stamp_ns(msg.stamp))
        self._count(topic)

    def on_string(self, topic: str, msg, ns: int) -> None:
        """``/episode``, ``/instruction``, ``/task/status``; the first two also go to the log."""
        self.strings[topic].log(C.data_json(msg), log_time=ns)
        if topic in (T.EPISODE, T.INSTRUCTION):
            self.log.log(C.event_log(f"{topic}: {msg.data}", ns, "stack_runner"), log_time=ns)
        self._count(topic)

    def on_diagnostics(self, msg) -> None:
        """``/diagnostics``: mirrored, and its non-OK statuses as Log entries."""
        ns = C.stamp_ns(msg.header.stamp)
        self.diagnostics.log(C.diagnostics_json(msg), log_time=ns)
        for entry in C.diagnostics_logs(msg):
            self.log.log(entry, log_time=ns)
        self._count(T.DIAGNOSTICS)

    def on_image(self, topic: str, msg) -> None:
        """``/camera/<name>/image_raw`` (Image): a RawImage channel per camera, made on first use."""
        ch = self.images.get(topic)
        if ch is None:
            ch = self.images[topic] = RawImageChannel(topic, context=self.ctx)
        if ch.has_sinks():
            ch.log(C.raw_image(msg), log_time=C.stamp_ns(msg.header.stamp))
            self._count(topic)

    def on_chunk(self, chunk: np.ndarray, ns: int) -> None:
        """A checked ``/action_chunk`` (T x D deltas, observation stamp ``ns``): the planned
        path from each arm's last command at or before ``ns`` (arms without one are skipped)."""
        anchors = {}
        with self._lock:
            for arm, hist in self._anchors.items():
                before = [h for h in hist if h[0] <= ns] or list(hist)[:1]
                if before:
                    anchors[arm] = before[-1][1:]
        if not anchors:
            return
        scene, poses = C.planned_path(chunk, ns, anchors, self.spec)
        self.path.log(scene, log_time=ns)
        for arm, p in poses.items():
            self.planned[arm].log(p, log_time=ns)
        self._count(PLANNED_PATH)

    def close(self) -> None:
        """Stop the server and its front (clients are disconnected)."""
        self.front.close()
        self.server.stop()

"""The live view serves clients that speak the protocol as ``foxglove.websocket.v1``:
Foxglove's own ``@foxglove/ws-protocol`` client (npm 0.8, with ``ws``, as Lichtblick and older
Foxglove use it), offering only that name, connects to a :class:`LiveView`, subscribes to the
poses, the planned path, a camera and the diagnostics, and the messages it prints are decoded
here with the schemas the server advertised (protobuf descriptors, JSON Schema) and compared
with what the view was fed. Skipped, with the reason, without node or npm or when npm cannot
install the client (offline). Also: a plain client offering either name alone is answered
under that name, and the handshake rewriting leaves every other offer as it is."""
from __future__ import annotations

import base64
import json
import os
import shutil
import subprocess
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("foxglove")
geometry_msgs = pytest.importorskip("geometry_msgs.msg")
from builtin_interfaces.msg import Time  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue  # noqa: E402
from sensor_msgs.msg import Image  # noqa: E402
from std_msgs.msg import Header  # noqa: E402

from hermite_vla_ros.config import load_config  # noqa: E402
from hermite_vla_ros.foxglove.live import PLANNED_PATH, LiveView  # noqa: E402
from vla_contracts import topics as T  # noqa: E402

pytestmark = pytest.mark.timeout(300)
PACKAGES = ["@foxglove/ws-protocol@0.8", "ws@8"]
CAMERA = "/camera/scene/image_raw"
POSITION = (0.41, -0.07, 0.33)
WANT = {T.ee_command("arm"): "foxglove.PoseInFrame", T.ee_pose("arm"): "foxglove.PoseInFrame",
        PLANNED_PATH: "foxglove.SceneUpdate", CAMERA: "foxglove.RawImage",
        T.DIAGNOSTICS: "diagnostic_msgs/msg/DiagnosticArray"}

CLIENT_JS = r"""
// Connects with @foxglove/ws-protocol's FoxgloveClient offering only its own subprotocol,
// subscribes to the wanted topics, prints one JSON object: channels and 3 messages per topic.
const { FoxgloveClient } = require("@foxglove/ws-protocol");
const WebSocket = require("ws");
const [url, wantJson] = process.argv.slice(2);
const want = JSON.parse(wantJson);
const ws = new WebSocket(url, [FoxgloveClient.SUPPORTED_SUBPROTOCOL]);
const client = new FoxgloveClient({ ws });
const channels = {}, bySub = {}, got = {};
const done = (code, extra) => {
  console.log(JSON.stringify({ protocol: ws.protocol, offered: FoxgloveClient.SUPPORTED_SUBPROTOCOL,
                               channels, got, ...extra }));
  process.exit(code);
};
setTimeout(() => done(3, { error: "timed out" }), 60000);
ws.on("unexpected-response", (_req, res) => done(4, { error: `HTTP ${res.statusCode}` }));
client.on("error", (e) => done(5, { error: String(e && e.message || e) }));
client.on("advertise", (chs) => {
  for (const ch of chs) {
    if (!want.includes(ch.topic) || channels[ch.topic]) continue;
    channels[ch.topic] = ch;
    bySub[client.subscribe(ch.id)] = ch.topic;
  }
});
client.on("message", ({ subscriptionId, data }) => {
  const topic = bySub[subscriptionId];
  const list = (got[topic] = got[topic] || []);
  if (list.length < 3)
    list.push(Buffer.from(data.buffer, data.byteOffset, data.byteLength).toString("base64"));
  if (want.every((t) => (got[t] || []).length >= 3)) done(0, {});
});
"""


@pytest.fixture(scope="module")
def ws_protocol_client() -> Path:
    """A temporary directory with ``@foxglove/ws-protocol`` and ``ws`` installed from npm."""
    node, npm = shutil.which("node"), shutil.which("npm")
    if not node or not npm:
        pytest.skip(f"needs node and npm on PATH (node: {node}, npm: {npm})")
    tmp = Path(tempfile.mkdtemp(prefix="hvr_ws_protocol_"))
    try:
        proc = subprocess.run([npm, "install", "--no-audit", "--no-fund", "--loglevel=error",
                               "--prefix", str(tmp), *PACKAGES], capture_output=True, text=True,
                              timeout=180)
        if proc.returncode != 0:
            pytest.skip(f"npm install {' '.join(PACKAGES)} failed (offline?): "
                        f"{proc.stderr.strip()[-300:]}")
        (tmp / "client.js").write_text(CLIENT_JS)
        yield tmp
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _stamp(ns: int) -> Time:
    return Time(sec=ns // 10**9, nanosec=ns % 10**9)


def _feed(view: LiveView, stop: threading.Event) -> None:
    """Poses, chunks, a camera and diagnostics at about 20 Hz until ``stop``."""
    rgb = np.arange(4 * 6 * 3, dtype=np.uint8).reshape(4, 6, 3)
    chunk = np.zeros((view.spec.T, view.spec.D))
    chunk[:, 0] = 0.01  # 1 cm per step along x
    while not stop.is_set():
        ns = time.time_ns()
        header = Header(stamp=_stamp(ns), frame_id=view.spec.frame_id)
        for topic in (T.ee_command("arm"), T.ee_pose("arm")):
            pose = geometry_msgs.PoseStamped(header=header)
            pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = POSITION
            pose.pose.orientation.w = 1.0
            view.on_pose(topic, pose)
        view.on_chunk(chunk, ns)
        view.on_image(CAMERA, Image(header=header, height=4, width=6, encoding="rgb8", step=18,
                                    data=rgb.tobytes()))
        view.on_diagnostics(DiagnosticArray(header=header, status=[DiagnosticStatus(
            level=DiagnosticStatus.WARN, name="chunk_executor", message="late ticks",
            values=[KeyValue(key="late", value="3")])]))
        stop.wait(0.05)


def _protobuf_class(channel: dict):
    """The message class of a protobuf channel, built from the advertised descriptor set."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(channel["schema"]))
    pool = descriptor_pool.DescriptorPool()
    for f in fds.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(channel["schemaName"]))


@pytest.mark.slow  # npm install
def test_a_ws_protocol_client_offering_the_old_name_decodes_the_live_topics(ws_protocol_client):
    view = LiveView(load_config("franka_sim").chunk, port=0, image_topics=(CAMERA,))
    stop = threading.Event()
    feeder = threading.Thread(target=_feed, args=(view, stop), daemon=True)
    feeder.start()
    try:
        proc = subprocess.run(["node", "client.js", f"ws://127.0.0.1:{view.port}",
                               json.dumps(sorted(WANT))], cwd=ws_protocol_client,
                              capture_output=True, text=True, timeout=120,
                              env=dict(os.environ, NODE_PATH=str(ws_protocol_client /
                                                                 "node_modules")))
    finally:
        stop.set()
        feeder.join(5.0)
        view.close()
    assert proc.returncode == 0, f"client exit {proc.returncode}: {proc.stdout[-2000:]}" \
                                 f"{proc.stderr[-2000:]}"
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["offered"] == "foxglove.websocket.v1" and out["protocol"] == out["offered"]
    assert {t: out["channels"][t]["schemaName"] for t in WANT} == WANT
    msgs = {t: [base64.b64decode(m) for m in out["got"][t]] for t in WANT}

    for topic in (T.ee_command("arm"), T.ee_pose("arm")):
        cls = _protobuf_class(out["channels"][topic])
        pose = cls.FromString(msgs[topic][0])
        got = (pose.pose.position.x, pose.pose.position.y, pose.pose.position.z)
        assert np.allclose(got, POSITION) and pose.frame_id == view.spec.frame_id

    scene = _protobuf_class(out["channels"][PLANNED_PATH]).FromString(msgs[PLANNED_PATH][0])
    (entity,) = scene.entities
    assert entity.id == "planned_path/arm"
    xs = [p.x for p in entity.lines[0].points]
    assert len(xs) == view.spec.T + 1 and np.allclose(np.diff(xs), 0.01)  # the planned 1 cm steps
    assert np.isclose(xs[0], POSITION[0])  # from the commanded pose

    image = _protobuf_class(out["channels"][CAMERA]).FromString(msgs[CAMERA][0])
    assert (image.width, image.height, image.encoding, image.step) == (6, 4, "rgb8", 18)
    assert image.data == np.arange(72, dtype=np.uint8).tobytes()

    assert out["channels"][T.DIAGNOSTICS]["encoding"] == "json"
    diag = json.loads(msgs[T.DIAGNOSTICS][0])
    assert [(s["name"], s["level"], s["message"], s["values"]) for s in diag["status"]] == [
        ("chunk_executor", 1, "late ticks", [{"key": "late", "value": "3"}])]
    assert view.front.renamed >= 1  # served through the renamed handshake


@pytest.mark.parametrize("name", ["foxglove.websocket.v1", "foxglove.sdk.v1"])
def test_either_name_alone_gets_the_server_info_under_that_name(name):
    """A plain ``websockets`` client offering one name: the handshake answers that name and
    the first frame is the protocol's serverInfo."""
    import asyncio

    import websockets

    async def first_frame(port: int) -> tuple[str, dict]:
        async with websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=[name]) as ws:
            return ws.subprotocol, json.loads(await asyncio.wait_for(ws.recv(), 10.0))

    view = LiveView(load_config("franka_sim").chunk, port=0)
    try:
        chosen, info = asyncio.run(first_frame(view.port))
    finally:
        view.close()
    assert chosen == name
    assert info["op"] == "serverInfo" and info["name"] == "hermite_vla_ros"


def test_the_sdk_name_and_mixed_offers_pass_unchanged():
    from hermite_vla_ros.foxglove.subprotocols import rewrite_request, rewrite_response

    def request(protocols: str) -> bytes:
        return (b"GET / HTTP/1.1\r\nHost: x\r\nUpgrade: websocket\r\n"
                b"sec-websocket-protocol: " + protocols.encode() + b"\r\nX: y\r\n\r\n")

    for offer in ("foxglove.sdk.v1", "foxglove.websocket.v1, foxglove.sdk.v1", "other.v2"):
        assert rewrite_request(request(offer)) == (request(offer), False)
    new, renamed = rewrite_request(request("foxglove.websocket.v1"))
    assert renamed and b"Sec-WebSocket-Protocol: foxglove.sdk.v1\r\n" in new
    assert b"foxglove.websocket.v1" not in new and new.endswith(b"X: y\r\n\r\n")
    answer = b"HTTP/1.1 101 Switching Protocols\r\nsec-websocket-protocol: foxglove.sdk.v1\r\n\r\n"
    assert rewrite_response(answer) == (b"HTTP/1.1 101 Switching Protocols\r\n"
                                        b"Sec-WebSocket-Protocol: foxglove.websocket.v1\r\n\r\n")

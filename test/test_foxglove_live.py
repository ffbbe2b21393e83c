"""``hermite-vla stack --foxglove PORT``: a client speaking the Foxglove WebSocket protocol
(the ``websockets`` package, nothing of foxglove-sdk; it offers the subprotocols
``foxglove.websocket.v1`` and ``foxglove.sdk.v1``: the same protocol, the second is the name
foxglove-sdk servers and foxglove_bridge >= 3 accept, the first the one older clients send)
connects to the live view of a short real stack run (MuJoCo stand-in, untrained policy),
checks that the stack's topics are advertised with the expected schemas, subscribes, and
checks that messageData frames arrive on each: EE command and measured pose (protobuf
PoseInFrame, decoded here from the wire format), the planned path of the chunks
(SceneUpdate), seams (the Header's JSON mirror), cameras (RawImage) and diagnostics.
Also: the layout file in the repo names only channels the live view serves."""
from __future__ import annotations

import asyncio
import json
import os
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hermite_vla_ros.config import load_config
from hermite_vla_ros.policy.backend import untrained_checkpoint

ROOT = Path(__file__).resolve().parent.parent
CONFIG = "config/franka_sim.yaml"
pytestmark = pytest.mark.timeout(300)
pytest.importorskip("foxglove")

WANT = {  # topic -> schema name it must be advertised with
    "/arm/ee_command": "foxglove.PoseInFrame",
    "/arm/ee_pose": "foxglove.PoseInFrame",
    "/foxglove/planned_path": "foxglove.SceneUpdate",
    "/executor/seam": "std_msgs/msg/Header",
    "/arm/gripper_command": "std_msgs/msg/Float64",
    "/camera/scene/image_raw": "foxglove.RawImage",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def protobuf_fields(data: bytes) -> dict[int, list]:
    """Protocol-buffer wire format -> field number -> values (varint int, fixed64/32 bytes,
    length-delimited bytes); enough to read nested foxglove messages without protobuf."""
    out: dict[int, list] = {}
    i = 0
    while i < len(data):
        key, i = _varint(data, i)
        field, wire = key >> 3, key & 7
        if wire == 0:
            value, i = _varint(data, i)
        elif wire == 1:
            value, i = data[i:i + 8], i + 8
        elif wire == 5:
            value, i = data[i:i + 4], i + 4
        elif wire == 2:
            n, i = _varint(data, i)
            value, i = data[i:i + n], i + n
        else:
            raise ValueError(f"wire type {wire} not handled")
        out.setdefault(field, []).append(value)
    return out


def _varint(data: bytes, i: int) -> tuple[int, int]:
    shift = value = 0
    while True:
        b = data[i]
        i += 1
        value |= (b & 0x7F) << shift
        shift += 7
        if not b & 0x80:
            return value, i


def _position(pose_in_frame: bytes) -> list[float]:
    """PoseInFrame (timestamp 1, frame_id 2, pose 3) -> pose.position (1) x y z (doubles 1..3)."""
    pose = protobuf_fields(protobuf_fields(pose_in_frame)[3][0])
    pos = protobuf_fields(pose[1][0])
    return [struct.unpack("<d", pos[k][0])[0] if k in pos else 0.0 for k in (1, 2, 3)]


async def _watch(port: int, proc: subprocess.Popen) -> tuple[dict, dict]:
    """Connect (retrying while the stack starts), subscribe to WANT as it is advertised,
    collect messageData payloads per topic until the stack stops (the server goes away)."""
    from websockets.asyncio.client import connect
    from websockets.exceptions import ConnectionClosed

    deadline = time.monotonic() + 180
    while True:
        try:
            ws = await connect(f"ws://127.0.0.1:{port}", max_size=None,
                               subprotocols=["foxglove.websocket.v1", "foxglove.sdk.v1"])
            break
        except OSError:
            assert proc.poll() is None, "the stack exited before the live view came up"
            assert time.monotonic() < deadline, "no Foxglove server came up"
            await asyncio.sleep(0.5)
    assert ws.subprotocol in ("foxglove.websocket.v1", "foxglove.sdk.v1"), ws.subprotocol
    channels, by_sub, got = {}, {}, {}
    info = None
    async with ws:
        while time.monotonic() < deadline and proc.poll() is None:
            try:
                frame = await asyncio.wait_for(ws.recv(), timeout=1.0)
            except asyncio.TimeoutError:
                continue
            except ConnectionClosed:
                break
            if isinstance(frame, str):
                msg = json.loads(frame)
                if msg["op"] == "serverInfo":
                    info = msg
                elif msg["op"] == "advertise":
                    subs = []
                    for ch in msg["channels"]:
                        channels[ch["topic"]] = ch
                        if ch["topic"] in WANT:
                            sid = len(by_sub) + 1
                            by_sub[sid] = ch["topic"]
                            subs.append({"id": sid, "channelId": ch["id"]})
                    if subs:
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
            elif frame[0] == 0x01:  # messageData: op, subscription id u32, log time u64, payload
                sid, log_time = struct.unpack_from("<IQ", frame, 1)
                got.setdefault(by_sub[sid], []).append((log_time, frame[13:]))
    assert info is not None and info["name"] == "hermite_vla_ros", info
    return channels, got


def test_stack_serves_live_topics_to_a_foxglove_client(tmp_path, ros_domain):
    _ctx, domain = ros_domain
    ckpt = untrained_checkpoint(load_config(CONFIG), tmp_path / "ckpt")
    port = _free_port()
    cmd = [sys.executable, "-m", "hermite_vla_ros.cli.main", "stack", "--config", CONFIG,
           "--duration", "6", "--episodes", "1", "--no-record", "--checkpoint", str(ckpt),
           "--no-stop-on-success", "--log-dir", str(tmp_path / "logs"), "--foxglove", str(port),
           "--json"]
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    try:
        channels, got = asyncio.run(_watch(port, proc))
        out, err = proc.communicate(timeout=180)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, f"stack failed:\n{out}\n{err}"
    result = json.loads(out)
    assert result["exit_codes"].get("foxglove_bridge_node") == 0, result["exit_codes"]
    for topic, schema in WANT.items():
        assert topic in channels, f"{topic} not advertised; advertised: {sorted(channels)}"
        assert channels[topic]["schemaName"] == schema, channels[topic]
    missing = [t for t in WANT if not got.get(t)]
    assert not missing, f"no messages on {missing}; counts {({t: len(v) for t, v in got.items()})}"
    # EE command: a real pose in the workspace, at the control rate, stamped in sim time
    cmd_msgs = got["/arm/ee_command"]
    assert len(cmd_msgs) >= 30, len(cmd_msgs)
    x, y, z = _position(cmd_msgs[-1][1])
    assert 0.1 < x < 1.0 and -0.6 < y < 0.6 and 0.0 < z < 1.0, (x, y, z)
    times = [t for t, _ in cmd_msgs]
    assert times == sorted(times) and times[0] > 0
    # seams: the JSON mirror of std_msgs/Header, stamped like the EE commands
    seam = json.loads(got["/executor/seam"][-1][1])
    assert set(seam) == {"stamp", "frame_id"} and seam["stamp"]["sec"] * 10**9 + seam["stamp"]["nanosec"] > 0
    # planned path: one line entity for the arm, T + 1 points
    scene = protobuf_fields(got["/foxglove/planned_path"][-1][1])
    entity = protobuf_fields(scene[2][0])  # SceneUpdate.entities = 2
    assert entity[3][0] == b"planned_path/arm"  # SceneEntity.id = 3
    line = protobuf_fields(entity[11][0])  # SceneEntity.lines = 11
    assert len(line[5]) == load_config(CONFIG).chunk.T + 1  # LinePrimitive.points = 5
    diag = json.loads(got["/diagnostics"][-1][1])
    assert diag["status"] and {"level", "name", "values"} <= set(diag["status"][0])
    image = protobuf_fields(got["/camera/scene/image_raw"][-1][1])
    # RawImage: width 2, height 3 (fixed32), encoding 4, data 6
    width, height = (struct.unpack("<I", image[k][0])[0] for k in (2, 3))
    assert width > 0 and height > 0
    assert len(image[6][0]) == width * height * 3 and image[4][0] == b"rgb8"


def test_layout_names_only_served_channels():
    """config/foxglove_layout.json is a Foxglove layout whose topics the live view serves
    (and a recorded bag holds under the same names)."""
    layout = json.loads((ROOT / "config" / "foxglove_layout.json").read_text())
    assert "configById" in layout and "layout" in layout
    text = json.dumps(layout["configById"])
    topics = {t for t in WANT} | {"/foxglove/log", "/foxglove/planned_poses/arm", "/episode",
                                  "/camera/wrist/image_raw", "/arm/gripper_state",
                                  "/executor/chunk_request", "/instruction", "/task/status"}
    import re

    named = set(re.findall(r'"(/[a-z_/]+?)(?:\.|")', text))
    assert named and named <= topics, f"layout names unserved topics: {sorted(named - topics)}"

"""Malformed control frames and foreign byte orders get one clear line, never a traceback.

Real server (:class:`ServerThread` on 127.0.0.1) and the openpi-style client, which packs
whatever it is given (so a control frame can carry an array, and a state can travel
big-endian).
"""
from __future__ import annotations

import logging

import numpy as np
import pytest
import websockets

from openpi_style_client import OpenpiStyleClient, packb
from policy_server.server.codec import unpackb
from policy_server.server.config import ServerConfig
from policy_server.server.errors import SchemaError
from policy_server.server.schema import check_observation
from policy_server.server.server import ServerThread
from test_server_helpers import TinyTorchPolicy, make_obs

pytestmark = pytest.mark.timeout(60)


def _refusal(client: OpenpiStyleClient, frame: bytes) -> tuple[str, int, str]:
    """Send ``frame``; return the text reply and the close code and reason that follow."""
    text = client.send_raw(frame)
    with pytest.raises(websockets.ConnectionClosed) as info:
        client.ws.recv(timeout=5)
    assert info.value.rcvd is not None
    return text, info.value.rcvd.code, info.value.rcvd.reason


@pytest.mark.parametrize("ctrl, expected", [
    ({"__ctrl__": np.arange(3.0)}, "'__ctrl__' = a '<f8' array of shape [3]"),
    ({"__ctrl__": None}, "'__ctrl__' = a NoneType"),
    ({"__ctrl__": ["reset"]}, "'__ctrl__' = a list"),
    ({"__ctrl__": {"a": 1}}, "'__ctrl__' = a dict"),
    ({"__ctrl__": "reset", "episode": np.zeros(2, np.float32)},
     "key 'episode' = a '<f4' array of shape [2]"),
])
def test_a_malformed_control_frame_gets_one_line_and_a_close_reason(ctrl, expected, caplog):
    policy = TinyTorchPolicy()
    with ServerThread(policy, ServerConfig(port=0)) as srv:
        client = OpenpiStyleClient(srv.url)
        with caplog.at_level(logging.INFO):
            text, code, reason = _refusal(client, packb(ctrl))
        assert text.startswith("bad control frame:") and expected in text, text
        assert code == 1011 and reason.startswith("bad control frame:"), reason
        assert not [r for r in caplog.records if r.exc_info], "a traceback was logged"
        other = OpenpiStyleClient(srv.url)  # the server is unharmed
        assert other.infer(make_obs(policy, 0))["actions"].shape == (10, 7)
        other.close()


def test_a_big_endian_state_is_served_like_the_native_one():
    policy = TinyTorchPolicy()
    obs = make_obs(policy, 5)
    swapped = dict(obs, state=obs["state"].astype(">f4"))
    assert packb(swapped) != packb(obs)  # the wire bytes really differ
    with ServerThread(policy, ServerConfig(port=0)) as srv:
        client = OpenpiStyleClient(srv.url)
        native = client.infer(obs)["actions"]
        big = client.infer(swapped)["actions"]
        np.testing.assert_array_equal(big, native)
        assert srv.server.refusals == 0
        client.close()


def test_the_codec_turns_foreign_byte_order_into_native_values():
    for dtype in (">f4", ">i2", ">f8", ">u4"):
        arr = np.arange(6).reshape(2, 3).astype(dtype)
        out = unpackb(packb({"a": arr}))["a"]
        assert out.dtype.isnative and out.dtype == arr.dtype.newbyteorder("=")
        np.testing.assert_array_equal(out, arr)
        out[0, 0] = 7  # a writable copy


def test_a_schema_mismatch_of_byte_order_names_it():
    spec = {"state": {"shape": [2], "dtype": "float32"}}
    with pytest.raises(SchemaError) as info:  # in-process callers skip the codec
        check_observation({"state": np.zeros(2, ">f4")}, spec)
    msg = str(info.value)
    assert "'>f4' (float32, big-endian)" in msg and "native byte order" in msg, msg
    with pytest.raises(SchemaError, match="dtype float64, expected float32$"):
        check_observation({"state": np.zeros(2, np.float64)}, spec)

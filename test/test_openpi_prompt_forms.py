"""The policy server takes the prompt in every form openpi's own packer sends it: ``str``,
``bytes``, and 0-d or 1-element numpy unicode / bytes arrays (openpi's msgpack-numpy passes
``<U`` arrays through, its transforms call ``.item()`` on them). A real ServerThread, driven
by the openpi-style client (test/openpi_style_client.py: openpi's packer re-implemented, none
of our codec); each form gets the same actions as the plain ``str`` and the policy sees a
plain ``str``. Object / void / complex dtypes, longer text arrays, non-UTF-8 bytes (a pickle)
and non-text prompts are still refused with the reason (a text reply, then the server closes
that connection with code 1011, as for every bad frame) and the server keeps serving."""
from __future__ import annotations

import pickle
import re

import msgpack
import numpy as np
import pytest
import websockets

from openpi_style_client import OpenpiStyleClient, packb
from policy_server.server.config import ServerConfig
from policy_server.server.schema import TEXT_FORMS
from policy_server.server.server import ServerThread
from test_server_helpers import TinyTorchPolicy, make_obs

pytestmark = pytest.mark.timeout(120)
PROMPT = "greif den Würfel"  # non-ASCII: UTF-8 bytes and <U arrays differ in width


class PromptRecordingPolicy(TinyTorchPolicy):
    """TinyTorchPolicy that also keeps each prompt it was given (value and type)."""

    def __init__(self) -> None:
        super().__init__()
        self.prompts: list[object] = []

    def infer_batch(self, observations):
        self.prompts += [o["prompt"] for o in observations]
        return super().infer_batch(observations)


FORMS = {
    "str": PROMPT,
    "bytes": PROMPT.encode(),
    "np.str_": np.str_(PROMPT),
    "unicode 0-d": np.array(PROMPT),
    "unicode 1 element": np.array([PROMPT]),
    "unicode 1x1": np.array([[PROMPT]]),
    "bytes 0-d": np.array(PROMPT.encode()),
    "bytes 1 element": np.array([PROMPT.encode()]),
}


@pytest.fixture(scope="module")
def server():
    policy = PromptRecordingPolicy()
    with ServerThread(policy, ServerConfig(port=0)) as srv:
        yield policy, srv


@pytest.fixture
def served(server):
    policy, srv = server
    client = OpenpiStyleClient(srv.url)
    yield policy, client
    client.close()


def _refusal(client: OpenpiStyleClient, frame: bytes) -> str:
    """Send a frame the server must refuse; returns the reason (a text reply, then the
    connection is closed with code 1011)."""
    reply = client.send_raw(frame)
    assert isinstance(reply, str), reply
    with pytest.raises(websockets.ConnectionClosed) as info:
        client.ws.recv(timeout=5)
    assert info.value.rcvd is not None and info.value.rcvd.code == 1011, info.value
    return reply


def test_metadata_names_the_accepted_prompt_forms(served):
    _policy, client = served
    leaf = client.metadata["observation_spec"]["prompt"]
    assert leaf["dtype"] == "str" and leaf["accepts"] == list(TEXT_FORMS)
    assert any("'<U'" in f for f in leaf["accepts"]) and "bytes (UTF-8)" in leaf["accepts"]


@pytest.mark.parametrize("form", sorted(FORMS))
def test_every_openpi_prompt_form_gets_actions(served, form):
    policy, client = served
    obs = make_obs(policy, seed=3)
    want = client.infer(dict(obs, prompt=PROMPT))["actions"]
    got = client.infer(dict(obs, prompt=FORMS[form]))
    assert not isinstance(got, str), got
    np.testing.assert_array_equal(got["actions"], want)
    assert policy.prompts[-1] == PROMPT and type(policy.prompts[-1]) is str


def _nd(dtype: str, data: bytes, shape: list[int]) -> dict:
    return {b"__ndarray__": True, b"data": data, b"dtype": dtype, b"shape": shape}


def _frame_with_prompt(policy, prompt) -> bytes:
    obs = make_obs(policy, seed=4)
    obs["prompt"] = prompt
    return packb(obs)


REFUSED = {
    "two-element unicode array": (np.array([PROMPT, PROMPT]), "text array of shape \\[2\\]"),
    "object dtype": (_nd("|O", b"\0" * 8, [1]), "object"),
    "void dtype": (_nd("|V8", b"\0" * 8, [1]), "void"),
    "complex dtype": (_nd("<c8", b"\0" * 8, [1]), "complex"),
    "pickled bytes": (pickle.dumps({"x": 1}), "not UTF-8 text"),
    "float array": (np.zeros(1, np.float32), "expected text, got a '<f4' array"),
    "integer": (5, "expected text, got int"),
}


@pytest.mark.parametrize("case", sorted(REFUSED))
def test_refused_prompts_get_the_reason_and_the_server_keeps_serving(server, case):
    policy, srv = server
    prompt, match = REFUSED[case]
    before = len(policy.prompts)
    client = OpenpiStyleClient(srv.url)
    reason = _refusal(client, _frame_with_prompt(policy, prompt))
    assert re.search(match, reason), reason
    assert len(policy.prompts) == before  # never reached the policy
    again = OpenpiStyleClient(srv.url)
    assert not isinstance(again.infer(make_obs(policy, seed=5, prompt=PROMPT)), str)
    again.close()


def test_a_pickle_frame_is_refused_not_unpickled(server):
    policy, srv = server
    assert "malformed msgpack" in _refusal(OpenpiStyleClient(srv.url),
                                           pickle.dumps(make_obs(policy, seed=6)))
    ext = msgpack.packb({"prompt": msgpack.ExtType(1, b"\x80\x04")})
    assert "extension type" in _refusal(OpenpiStyleClient(srv.url), ext)

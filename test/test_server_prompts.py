"""Prompts cannot starve the robot: the length limit and the prompt worker.

Real server (:class:`ServerThread` on 127.0.0.1) and the openpi-style client. A prompt over
``max_prompt_chars`` is refused with one line naming the limit and the length, and the same
connection then serves the next request. A request whose prompt is unseen waits alone for its
embedding (on the server's prompt worker) while requests with known prompts are served.
"""
from __future__ import annotations

import threading
import time

import pytest

from openpi_style_client import OpenpiStyleClient
from policy_server.server.config import ServerConfig
from policy_server.server.server import ServerThread
from test_server_helpers import TinyTorchPolicy, make_obs

pytestmark = pytest.mark.timeout(60)


class SlowPromptPolicy(TinyTorchPolicy):
    """Knows ``known`` prompts; embedding any other blocks until the test opens the gate
    (a stand-in for a text encoder busy with a long prompt). Records which thread embeds."""

    def __init__(self, known: tuple[str, ...] = ("stack the cubes",), **kw) -> None:
        super().__init__(**kw)
        self.known = set(known)
        self.gate = threading.Event()
        self.embedding = threading.Event()
        self.embed_threads: list[str] = []

    def prompt_ready(self, prompt: str) -> bool:
        return prompt in self.known

    def prepare_prompt(self, prompt: str) -> None:
        self.embed_threads.append(threading.current_thread().name)
        self.embedding.set()
        assert self.gate.wait(20), "test never opened the gate"
        self.known.add(prompt)

    def infer_batch(self, observations):
        assert all(o["prompt"] in self.known for o in observations), "unseen prompt inferred"
        return super().infer_batch(observations)


def test_a_long_prompt_is_refused_naming_the_limit_and_the_connection_stays_open():
    policy = TinyTorchPolicy()
    with ServerThread(policy, ServerConfig(port=0)) as srv:
        client = OpenpiStyleClient(srv.url)
        assert client.metadata["server"]["max_prompt_chars"] == 2048
        reply = client.send_raw(client._packer.pack(make_obs(policy, 0, prompt="x" * 2049)))
        assert isinstance(reply, str), reply
        assert "2049 characters" in reply and "limit of 2048" in reply, reply
        assert "max_prompt_chars" in reply and "'prompt'" in reply, reply
        ok = client.infer(make_obs(policy, 1, prompt="y" * 2048))  # same connection
        assert ok["actions"].shape == (policy.T, policy.D)
        assert srv.server.refusals == 1 and len(srv.server.sessions) == 1
        client.close()


def test_the_prompt_limit_is_a_setting():
    policy = TinyTorchPolicy()
    with ServerThread(policy, ServerConfig(port=0, max_prompt_chars=10)) as srv:
        client = OpenpiStyleClient(srv.url)
        reply = client.send_raw(client._packer.pack(make_obs(policy, 0, prompt="stack it up")))
        assert isinstance(reply, str) and "11 characters" in reply and "limit of 10" in reply
        assert client.infer(make_obs(policy, 0, prompt="stack"))["actions"].shape == (10, 7)
        client.close()


def test_an_unseen_prompt_waits_alone_while_known_prompts_are_served():
    policy = SlowPromptPolicy()
    with ServerThread(policy, ServerConfig(port=0)) as srv:
        robot, other = OpenpiStyleClient(srv.url), OpenpiStyleClient(srv.url)
        replies: dict = {}
        flood = threading.Thread(target=lambda: replies.__setitem__(
            "other", other.infer(make_obs(policy, 1, prompt="a brand new instruction"))))
        flood.start()
        assert policy.embedding.wait(10), "the unseen prompt was never embedded"
        t0 = time.monotonic()
        for i in range(5):  # the robot's known prompt is served while the encoder is busy
            reply = robot.infer(make_obs(policy, 10 + i))
            assert reply["actions"].shape == (policy.T, policy.D)
        assert time.monotonic() - t0 < 5.0
        assert "other" not in replies  # still waiting for its embedding
        policy.gate.set()
        flood.join(10)
        assert replies["other"]["server_timing"]["prompt_ms"] > 0
        assert policy.embed_threads == ["prompt-encode_0"]  # the worker, not inference
        assert srv.server.prompt_worker.prepared == 1
        # now known: no second embedding
        other.infer(make_obs(policy, 2, prompt="a brand new instruction"))
        assert policy.embed_threads == ["prompt-encode_0"]
        robot.close()
        other.close()


def test_a_failing_prompt_encoder_refuses_that_request_with_a_reason():
    class BrokenEncoder(SlowPromptPolicy):
        def prepare_prompt(self, prompt: str) -> None:
            raise RuntimeError("encoder exploded")

    policy = BrokenEncoder()
    with ServerThread(policy, ServerConfig(port=0)) as srv:
        client = OpenpiStyleClient(srv.url)
        reply = client.send_raw(client._packer.pack(make_obs(policy, 0, prompt="new one")))
        assert reply == "prompt encoding failed (RuntimeError)"
        good = OpenpiStyleClient(srv.url)
        assert good.infer(make_obs(policy, 1))["actions"].shape == (10, 7)
        good.close()


def test_the_remote_backend_refuses_a_long_prompt_before_sending_it():
    from policy_server.server.client import WebsocketClientPolicy
    from policy_server.server.config import ClientConfig

    policy = TinyTorchPolicy()
    with ServerThread(policy, ServerConfig(port=0, max_prompt_chars=100)) as srv:
        client = WebsocketClientPolicy(ClientConfig(url=srv.url, api_key_env=""))
        with pytest.raises(ValueError, match="prompt of 101 characters is over the limit of 100"):
            client.infer(make_obs(policy, 0, prompt="p" * 101))
        assert srv.server.refusals == 0  # nothing was sent
        assert client.infer(make_obs(policy, 0))["actions"].shape == (10, 7)
        assert client.reconnects == 0
        client.close()


def test_the_server_applies_its_prompt_cache_settings_itself(tmp_path, monkeypatch):
    import numpy as np

    from policy_server.models import text_cache

    monkeypatch.setenv("HERMITE_PROMPT_CACHE", str(tmp_path))
    policy = SlowPromptPolicy()
    policy.gate.set()  # embedding returns at once
    cfg = ServerConfig(port=0, prompt_cache_entries=3, persist_prompts=("pour the water",))
    text_cache.clear_memory()
    try:
        with ServerThread(policy, cfg) as srv:
            assert policy.embed_threads and "pour the water" in policy.known  # before serving
            client = OpenpiStyleClient(srv.url)
            assert client.infer(make_obs(policy, 0, prompt="pour the water"))["actions"].shape \
                == (policy.T, policy.D)
            client.close()
        for i in range(5):
            text_cache.store(f"client prompt {i}", np.full(384, 0.05, np.float32))
        assert text_cache.cache_stats().entries == 3  # the server's bound, not the default
    finally:
        text_cache.clear_memory()
        text_cache.configure()

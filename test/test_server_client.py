"""``WebsocketClientPolicy`` (the ``remote`` backend) against the real server over loopback:
a real checkpoint's chunk equal to in-process inference, reconnect after a graceful restart
and after ``kill -9`` of ``hermite-vla serve``, bounded retries, request timeout, refusals,
auth, and the key map against an openpi-style server."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

from openpi_style_client import OpenpiStyleClient, OpenpiStyleServer
from vla_contracts.chunk_spec import ChunkSpec
from policy_server.policy import Policy
from policy_server.server.client import WebsocketClientPolicy
from policy_server.server.config import ClientConfig, ServerConfig
from policy_server.server.errors import (AuthError, RemotePolicyError, RequestTimeoutError,
                                         ServerUnavailableError)
from policy_server.server.server import ServerThread
from policy_server.server.schema import with_text_forms
from test_server_helpers import TinyTorchPolicy, make_obs

pytestmark = pytest.mark.timeout(240)  # hang guard; serve start-ups import torch (slow when loaded)
ROOT = Path(__file__).resolve().parent.parent


def _client(url: str, **kw) -> WebsocketClientPolicy:
    kw.setdefault("backoff_s", 0.05)
    kw.setdefault("backoff_max_s", 0.5)
    return WebsocketClientPolicy(ClientConfig(url=url, api_key_env="", **kw))


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory) -> Path:
    from policy_server.checkpoint import create_untrained_checkpoint
    from policy_server.models.config import ModelConfig

    from policy_server.models import text, text_cache

    path = tmp_path_factory.mktemp("ck") / "reg"
    path = create_untrained_checkpoint(path, ChunkSpec(T=10, W=5, K=2),
                                       ModelConfig(variant="reg", image_size=(32, 32)), seed=3)
    # its own instruction ships with it, as an author's checkpoint does: a restarted server
    # then starts without loading the text encoder (client prompts are never written to disk)
    np.savez(path / text_cache.CACHE_FILE,
             **text_cache.encode_file({"warm up": text.minilm_embedding("warm up")}))
    return path


def test_real_checkpoint_round_trip_equals_in_process(checkpoint):
    from policy_server.local_policy import LocalPolicy

    served = LocalPolicy.from_checkpoint(checkpoint, seed=0)
    reference = LocalPolicy.from_checkpoint(checkpoint, seed=0)
    with ServerThread(served, ServerConfig(port=0)) as srv:
        client = _client(srv.url)
        assert isinstance(client, Policy)
        assert client.metadata["action_spec"] == reference.metadata["action_spec"]
        assert client.metadata["observation_spec"] == with_text_forms(
            reference.metadata["observation_spec"])  # plus the accepted prompt forms
        openpi = OpenpiStyleClient(srv.url)
        obs = reference.dummy_observation()
        for i in range(3):  # same generator sequence on both sides
            obs = dict(obs, state=obs["state"] + np.float32(0.01 * i))
            expected = reference.infer(obs)["actions"]
            via = client if i != 1 else openpi
            got = via.infer(obs)
            np.testing.assert_array_equal(got["actions"], expected)
            assert got["actions"].shape == (10, 7) and got["actions"].dtype == np.float32
        result = client.infer(obs)
        reference.infer(obs)
        assert result["client_timing"]["round_trip_ms"] >= result["server_timing"]["infer_ms"]
        assert {"encode_ms", "decode_ms"} <= set(result["client_timing"])
        assert "policy_timing" in result and "prev_total_ms" in result["server_timing"]
        summary = client.latency_summary()
        assert summary["n"] == 3 and summary["p99_ms"] >= summary["p50_ms"] > 0
        client.reset()  # our server: a control frame, acknowledged
        openpi.close()
        client.close()


def test_reconnect_after_graceful_restart_and_refuse_other_checkpoint():
    policy = TinyTorchPolicy()
    obs = make_obs(policy, 1)
    first = ServerThread(policy, ServerConfig(port=0)).start()
    port = first.port
    client = _client(first.url, connect_retries=20)
    np.testing.assert_array_equal(client.infer(obs)["actions"], policy.infer(obs)["actions"])
    first.stop()
    with ServerThread(policy, ServerConfig(port=port)):
        np.testing.assert_array_equal(client.infer(obs)["actions"], policy.infer(obs)["actions"])
        assert client.reconnects == 1
    with ServerThread(TinyTorchPolicy(T=12), ServerConfig(port=port)):
        with pytest.raises(RemotePolicyError, match="different action_spec"):
            client.infer(obs)
    client.close()


def _start_serve(checkpoint: Path, port: int) -> tuple[subprocess.Popen, int]:
    env = dict(os.environ, HERMITE_VLA_API_KEY="")
    proc = subprocess.Popen(
        [sys.executable, "-m", "hermite_vla_ros.cli.main", "serve", "--checkpoint",
         str(checkpoint), "--port", str(port), "--log-level", "WARNING"],
        cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines = []
    for line in proc.stdout:
        lines.append(line)
        if line.startswith("serving "):
            return proc, int(line.split("ws://127.0.0.1:")[1].split()[0])
    proc.wait(5)
    raise AssertionError(f"hermite-vla serve exited early: {''.join(lines)}")


def test_client_reconnects_after_server_killed(checkpoint):
    from policy_server.local_policy import LocalPolicy

    reference = LocalPolicy.from_checkpoint(checkpoint, seed=0, warmup=False)
    obs = reference.dummy_observation()
    proc, port = _start_serve(checkpoint, 0)
    try:
        client = _client(f"127.0.0.1:{port}", connect_retries=60, request_timeout_s=30)
        # another process may run torch with another intra-op thread count, so float32
        # reductions can differ in the last bits (exact equality is tested in-process above)
        np.testing.assert_allclose(client.infer(obs)["actions"],
                                   reference.infer(obs)["actions"], rtol=1e-5, atol=1e-6)
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
        restarted: list = []
        restart = threading.Thread(target=lambda: restarted.append(_start_serve(checkpoint, port)))
        restart.start()  # the client's next request races the restart: it must retry
        try:
            got = client.infer(obs)["actions"]
        finally:
            restart.join(30)
            proc = restarted[0][0] if restarted else proc
        reference.reset()  # the new server process starts from the seed again
        np.testing.assert_allclose(got, reference.infer(obs)["actions"], rtol=1e-5, atol=1e-6)
        assert client.reconnects == 1 and client.connect_failures >= 1
        client.close()
    finally:
        proc.kill()
        proc.wait(10)


def test_bounded_retries_then_unavailable():
    import socket

    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(ServerUnavailableError, match="after 3 attempts"):
        _client(f"ws://127.0.0.1:{port}", connect_retries=2, connect_timeout_s=1)
    lazy = WebsocketClientPolicy(ClientConfig(url=f"127.0.0.1:{port}", connect_retries=0),
                                 connect_now=False)
    with pytest.raises(ServerUnavailableError, match="after 1 attempts"):
        lazy.infer({})


class _Slow(TinyTorchPolicy):
    def __init__(self) -> None:
        super().__init__()
        self.gate = threading.Event()

    def infer_batch(self, observations):
        if observations[0]["prompt"] == "slow":
            self.gate.wait(10)
        return super().infer_batch(observations)


def test_request_timeout_then_recovers_and_refusals_surface():
    policy = _Slow()
    with ServerThread(policy, ServerConfig(port=0, inference_threads=2,
                                           max_frame_bytes=64 * 1024)) as srv:
        client = _client(srv.url, request_timeout_s=0.3)
        obs = make_obs(policy, 2)
        with pytest.raises(RequestTimeoutError, match="within 0.3 s"):
            client.infer(dict(obs, prompt="slow"))
        policy.gate.set()
        np.testing.assert_array_equal(client.infer(obs)["actions"], policy.infer(obs)["actions"])
        bad = dict(obs, state=obs["state"].astype(np.float64))
        with pytest.raises(RemotePolicyError, match="'state': dtype float64") as info:
            client.infer(bad)
        assert info.value.code == 1011
        refusals = srv.server.refusals
        huge = dict(obs, images={"scene": np.zeros((200, 200, 3), np.uint8),
                                 "wrist": obs["images"]["wrist"]})
        with pytest.raises(ValueError, match="over the server's max_frame_bytes=65536"):
            client.infer(huge)
        assert srv.server.refusals == refusals  # refused locally, nothing sent
        with pytest.raises(ValueError, match="no key 'images/top'"):
            _client(srv.url, key_map=("images/top=x",)).infer(obs)
        np.testing.assert_array_equal(client.infer(obs)["actions"], policy.infer(obs)["actions"])
        client.close()


def test_auth_error_is_not_retried(monkeypatch):
    policy = TinyTorchPolicy()
    with ServerThread(policy, ServerConfig(port=0), api_key="k-123") as srv:
        with pytest.raises(AuthError, match="API key"):
            WebsocketClientPolicy(ClientConfig(url=srv.url, api_key_env="", connect_retries=50,
                                               backoff_s=1.0), api_key="nope")
        monkeypatch.setenv("MY_POLICY_KEY", "k-123")
        client = WebsocketClientPolicy(ClientConfig(url=srv.url, api_key_env="MY_POLICY_KEY"))
        obs = make_obs(policy, 3)
        np.testing.assert_array_equal(client.infer(obs)["actions"], policy.infer(obs)["actions"])
        client.close()


def test_key_map_talks_to_openpi_style_server():
    policy = TinyTorchPolicy()

    def openpi_infer(o: dict) -> dict:  # an openpi-keyed policy: LIBERO-style flat keys
        ours = {"images": {"scene": o["observation/image"],
                           "wrist": o["observation/wrist_image"]},
                "state": o["observation/state"], "prompt": o["prompt"]}
        return {"actions": policy.infer(ours)["actions"].astype(np.float64)}

    key_map = ("images/scene=observation/image", "images/wrist=observation/wrist_image",
               "state=observation/state")
    with OpenpiStyleServer(openpi_infer, {"policy": "pi05-like"}) as srv:
        client = _client(f"ws://127.0.0.1:{srv.port}", key_map=key_map)
        assert client.metadata == {"policy": "pi05-like"}
        obs = make_obs(policy, 4)
        result = client.infer(obs)
        np.testing.assert_array_equal(result["actions"], policy.infer(obs)["actions"])
        assert sorted(srv.requests[0]) == ["observation/image", "observation/state",
                                           "observation/wrist_image", "prompt"]
        assert "infer_ms" in result["server_timing"]
        client.reset()  # a plain openpi server has no control frames: nothing is sent
        client.infer(obs)
        assert len(srv.requests) == 2
        assert "prev_total_ms" in client.last_timing["server"]
        client.close()


def test_a_refusal_of_one_request_keeps_the_connection_and_bytes_prompts_are_checked():
    policy = TinyTorchPolicy()
    with ServerThread(policy, ServerConfig(port=0, max_prompt_chars=16)) as srv:
        client = _client(srv.url)
        obs = make_obs(policy, 0)
        for form in ("y" * 17, b"y" * 17):  # the text forms this codec sends
            with pytest.raises(ValueError, match="prompt of 17 characters is over the limit"):
                client.infer(dict(obs, prompt=form))  # refused here, in every text form
        assert srv.server.refusals == 0
        # a server refusal that is not followed by a close (as from a server that does not
        # advertise its limit, so the client cannot check first) keeps the connection
        del client.metadata["server"]["max_prompt_chars"]
        with pytest.raises(RemotePolicyError, match="over the limit of 16") as info:
            client.infer(dict(obs, prompt="y" * 17))
        assert info.value.code is None and srv.server.refusals == 1
        np.testing.assert_array_equal(client.infer(obs)["actions"], policy.infer(obs)["actions"])
        assert client.reconnects == 0 and srv.server.accepted == 1
        client.close()

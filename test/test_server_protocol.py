"""The websocket server over loopback, driven by a minimal openpi-style client.

Covers: metadata handshake, /healthz, round trip equal to in-process inference, API-key
refusal at the handshake, refusals of bad frames (oversized, malformed, random bytes, wrong
dtype/shape, text, failed inference) while another client keeps being served, inference off
the event loop, several clients at once, micro-batching and per-client session state.
"""
from __future__ import annotations

import threading
import urllib.request

import msgpack
import numpy as np
import pytest
import websockets
from websockets.exceptions import InvalidStatus

from openpi_style_client import OpenpiStyleClient, packb
from policy_server.server.config import ServerConfig
from policy_server.server.schema import TEXT_FORMS, example_observation, with_text_forms
from policy_server.server.server import ServerThread
from test_server_helpers import TinyTorchPolicy, make_obs, wait_until

pytestmark = pytest.mark.timeout(60)


class GatedPolicy(TinyTorchPolicy):
    """Blocks inside ``infer_batch`` until the test opens the gate (counts who is inside)."""

    def __init__(self, **kw) -> None:
        super().__init__(**kw)
        self.gate = threading.Event()
        self.inside = 0
        self._cv = threading.Condition()

    def infer_batch(self, observations):
        with self._cv:
            self.inside += 1
            self._cv.notify_all()
        assert self.gate.wait(20), "test never opened the gate"
        return super().infer_batch(observations)

    def wait_inside(self, n: int, timeout: float = 10) -> None:
        with self._cv:
            assert self._cv.wait_for(lambda: self.inside >= n, timeout), (self.inside, n)


class ExplodingPolicy(TinyTorchPolicy):
    def infer_batch(self, observations):
        if any(o["prompt"] == "explode" for o in observations):
            raise RuntimeError("secret internal detail /srv/model.bin")
        return super().infer_batch(observations)


def _cfg(**kw) -> ServerConfig:
    return ServerConfig(port=0, **kw)


def _closed_code(client: OpenpiStyleClient) -> tuple[int, str]:
    with pytest.raises(websockets.ConnectionClosed) as info:
        client.ws.recv(timeout=5)
    assert info.value.rcvd is not None
    return info.value.rcvd.code, info.value.rcvd.reason


def test_handshake_metadata_healthz_and_round_trip():
    policy = TinyTorchPolicy()
    with ServerThread(policy, _cfg(max_frame_bytes=1 << 20)) as srv:
        with urllib.request.urlopen(f"http://127.0.0.1:{srv.port}/healthz", timeout=5) as body:
            assert body.status == 200 and body.read() == b"OK\n"
        client = OpenpiStyleClient(srv.url)
        meta = client.metadata
        assert meta["observation_spec"] == with_text_forms(policy.metadata["observation_spec"])
        assert meta["observation_spec"]["prompt"]["accepts"] == list(TEXT_FORMS)
        assert meta["action_spec"]["T"] == 10 and meta["action_spec"]["D"] == 7
        assert meta["server"]["max_frame_bytes"] == 1 << 20 and meta["server"]["auth"] is False
        # a valid observation built from the handshake alone
        obs = example_observation(meta["observation_spec"], seed=5)
        first = client.infer(obs)
        np.testing.assert_array_equal(first["actions"], policy.infer(obs)["actions"])
        assert first["actions"].dtype == np.float32 and first["actions"].shape == (10, 7)
        assert {"infer_ms", "queue_ms", "decode_ms", "batch_size"} <= set(first["server_timing"])
        assert "prev_total_ms" not in first["server_timing"] and "policy_timing" in first
        obs2 = make_obs(policy, 9)
        second = client.infer(obs2)
        np.testing.assert_array_equal(second["actions"], policy.infer(obs2)["actions"])
        assert second["server_timing"]["prev_total_ms"] > 0
        client.close()


def test_api_key_checked_before_any_frame():
    policy = TinyTorchPolicy()
    with ServerThread(policy, _cfg(), api_key="s3cret-key") as srv:
        for key in (None, "wrong-key", "s3cret-ke"):
            with pytest.raises(InvalidStatus) as info:
                OpenpiStyleClient(srv.url, api_key=key)
            assert info.value.response.status_code == 401
            assert b"Api-Key" in info.value.response.body
        assert srv.server.accepted == 0 and policy.batch_sizes == []  # no handler ran
        client = OpenpiStyleClient(srv.url, api_key="s3cret-key")
        assert client.metadata["server"]["auth"] is True
        obs = make_obs(policy, 1)
        np.testing.assert_array_equal(client.infer(obs)["actions"], policy.infer(obs)["actions"])
        client.close()


def _bad_frames(policy: TinyTorchPolicy) -> list[tuple[str, bytes | str, str]]:
    good = make_obs(policy, 2)
    f64 = dict(good, state=good["state"].astype(np.float64))
    shape = dict(good, images=dict(good["images"], wrist=np.zeros((8, 16, 3), np.uint8)))
    missing = dict(good, images={"scene": good["images"]["scene"]})
    cplx = msgpack.packb({"state": {b"__ndarray__": True, b"data": b"\0" * 16,
                                    b"dtype": "<c8", b"shape": [2]}})
    rng = np.random.default_rng(7)
    frames = [("malformed", b"\xc1\xc1\xc1", "malformed msgpack"),
              ("truncated", packb(good)[:-10], "malformed msgpack"),
              ("wrong dtype", packb(f64), "'state': dtype float64, expected float32"),
              ("wrong shape", packb(shape), "'images/wrist': shape [8, 16, 3]"),
              ("missing key", packb(missing), "'images/wrist' is missing"),
              ("complex dtype", cplx, "complex"),
              ("not a map", packb([1, 2, 3]), "expected a map"),
              ("text frame", "hello", "expected a binary msgpack frame"),
              ("explode", packb(dict(good, prompt="explode")), "inference failed (RuntimeError)")]
    for i in range(4):
        frames.append((f"random {i}", rng.integers(0, 256, 64, dtype=np.uint8).tobytes(),
                       "bad "))
    return frames


def test_bad_frames_refused_while_other_client_is_served():
    policy = ExplodingPolicy()
    with ServerThread(policy, _cfg(max_frame_bytes=64 * 1024)) as srv:
        keeper = OpenpiStyleClient(srv.url)
        obs = make_obs(policy, 3)
        expected = policy.infer(obs)["actions"]
        for name, frame, reason in _bad_frames(policy):
            bad = OpenpiStyleClient(srv.url)
            reply = bad.send_raw(frame)
            assert isinstance(reply, str) and reason in reply, (name, reply)
            assert "secret" not in reply and "Traceback" not in reply, name
            code, close_reason = _closed_code(bad)
            assert code == 1011, name
            assert close_reason and close_reason in reply, name
            np.testing.assert_array_equal(keeper.infer(obs)["actions"], expected)
        # oversized: refused by the websocket layer before buffering (close 1009)
        big = OpenpiStyleClient(srv.url)
        big.ws.send(b"\0" * (64 * 1024 + 1))
        code, reason = _closed_code(big)
        assert code == 1009 and "exceeds limit of 65536 bytes" in reason
        np.testing.assert_array_equal(keeper.infer(obs)["actions"], expected)
        assert srv.server.refusals == len(_bad_frames(policy))
        keeper.close()


def test_inference_off_event_loop_two_clients_at_once():
    policy = GatedPolicy()
    with ServerThread(policy, _cfg(inference_threads=2)) as srv:
        obs = [make_obs(policy, 10), make_obs(policy, 11)]
        clients = [OpenpiStyleClient(srv.url), OpenpiStyleClient(srv.url)]
        results: list = [None, None]

        def call(i: int) -> None:
            results[i] = clients[i].infer(obs[i])

        threads = [threading.Thread(target=call, args=(i,)) for i in range(2)]
        threads[0].start()
        policy.wait_inside(1)
        # the event loop still answers while an inference is in progress
        with urllib.request.urlopen(f"http://127.0.0.1:{srv.port}/healthz", timeout=5) as body:
            assert body.status == 200
        threads[1].start()
        policy.wait_inside(2)  # both clients' inferences are running at the same time
        assert results == [None, None]
        policy.gate.set()
        for t in threads:
            t.join(10)
        for i in range(2):
            np.testing.assert_array_equal(results[i]["actions"],
                                          TinyTorchPolicy().infer(obs[i])["actions"])
        for c in clients:
            c.close()


@pytest.mark.parametrize("max_wait_ms", [5.0, 0.0])
def test_micro_batching_one_forward_pass_each_client_gets_its_own_chunk(max_wait_ms):
    """Requests already queued join the batch whatever the wait left (0 ms, or a loop that
    was descheduled past the deadline): only new arrivals are waited for."""
    policy = GatedPolicy()
    cfg = _cfg(max_batch=4, max_wait_ms=max_wait_ms)
    with ServerThread(policy, cfg) as srv:
        clients = [OpenpiStyleClient(srv.url) for _ in range(4)]
        obs = [make_obs(policy, 20 + i, prompt="p" * (i + 1)) for i in range(4)]
        results: list = [None] * 4

        def call(i: int) -> None:
            results[i] = clients[i].infer(obs[i])

        threads = [threading.Thread(target=call, args=(i,)) for i in range(4)]
        threads[0].start()
        policy.wait_inside(1)  # batch [0] runs; the next three must queue behind it
        for t in threads[1:]:
            t.start()
        wait_until(lambda: srv.server.engine.pending == 3, poll_s=0.005)
        policy.gate.set()
        for t in threads:
            t.join(10)
        assert policy.batch_sizes == [1, 3]
        reference = TinyTorchPolicy()
        for i in range(4):
            np.testing.assert_allclose(results[i]["actions"],
                                       reference.infer(obs[i])["actions"], rtol=1e-6, atol=1e-7)
            assert results[i]["server_timing"]["batch_size"] == (1 if i == 0 else 3)
        assert len({r["actions"].tobytes() for r in results}) == 4
        for c in clients:
            c.close()


def test_session_state_is_per_client():
    policy = TinyTorchPolicy()
    with ServerThread(policy, _cfg()) as srv:
        a, b = OpenpiStyleClient(srv.url), OpenpiStyleClient(srv.url)
        obs = make_obs(policy, 4)
        for c in (a, b, a):
            c.infer(obs)
        assert sorted(s.requests for s in srv.server.sessions.values()) == [1, 2]
        assert a.send_raw(packb({"__ctrl__": "reset"})) == {"__ack__": "reset"}
        assert "prev_total_ms" not in a.infer(obs)["server_timing"]  # A's history is gone
        assert "prev_total_ms" in b.infer(obs)["server_timing"]  # B's is not
        reply = a.send_raw(packb({"__ctrl__": "reboot"}))
        assert "unknown control command 'reboot'" in reply and "episode_start" in reply
        np.testing.assert_array_equal(b.infer(obs)["actions"], policy.infer(obs)["actions"])
        b.close()


def test_max_clients_refused_at_handshake():
    policy = TinyTorchPolicy()
    with ServerThread(policy, _cfg(max_clients=1)) as srv:
        first = OpenpiStyleClient(srv.url)
        with pytest.raises(InvalidStatus) as info:
            OpenpiStyleClient(srv.url)
        assert info.value.response.status_code == 503
        assert b"max_clients=1" in info.value.response.body
        first.close()
        wait_until(lambda: not srv.server.sessions, poll_s=0.005)
        OpenpiStyleClient(srv.url).close()


class GatedExplodingPolicy(GatedPolicy):
    def infer_batch(self, observations):
        out = super().infer_batch(observations)
        if any(o["prompt"] == "explode" for o in observations):
            raise RuntimeError("secret internal detail")
        return out


def test_batch_failure_refuses_only_the_culprit():
    policy = GatedExplodingPolicy()
    with ServerThread(policy, _cfg(max_batch=4, max_wait_ms=5.0)) as srv:
        a, b, c = (OpenpiStyleClient(srv.url) for _ in range(3))
        obs_a, obs_c = make_obs(policy, 30), make_obs(policy, 31)
        replies: dict = {}
        threads = [threading.Thread(target=lambda: replies.__setitem__("a", a.infer(obs_a)))]
        threads[0].start()
        policy.wait_inside(1)
        threads.append(threading.Thread(target=lambda: replies.__setitem__(
            "b", b.send_raw(packb(dict(obs_a, prompt="explode"))))))
        threads.append(threading.Thread(target=lambda: replies.__setitem__("c", c.infer(obs_c))))
        for t in threads[1:]:
            t.start()
        wait_until(lambda: srv.server.engine.pending == 2, poll_s=0.005)
        policy.gate.set()
        for t in threads:
            t.join(10)
        assert policy.batch_sizes[:2] == [1, 2]  # b and c shared a forward pass that failed
        assert replies["b"] == "inference failed (RuntimeError)"
        reference = TinyTorchPolicy()
        np.testing.assert_array_equal(replies["a"]["actions"], reference.infer(obs_a)["actions"])
        np.testing.assert_allclose(replies["c"]["actions"], reference.infer(obs_c)["actions"],
                                   rtol=1e-6, atol=1e-7)
        for cl in (a, c):
            cl.close()


def test_batching_does_not_wait_when_no_other_client_can_send():
    policy = TinyTorchPolicy()
    with ServerThread(policy, _cfg(max_batch=8, max_wait_ms=1000.0)) as srv:
        client = OpenpiStyleClient(srv.url)  # the only client: nobody to wait for
        reply = client.infer(make_obs(policy, 40))
        assert reply["server_timing"]["batch_size"] == 1
        assert reply["server_timing"]["queue_ms"] < 500.0  # max_wait_ms (1 s) not waited out
        client.close()

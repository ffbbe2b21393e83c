"""Idle clients give their slot to a newcomer; the robot's reserved slot cannot be taken.

Real server (:class:`ServerThread` on 127.0.0.1) and openpi-style clients. ``idle_timeout_s``
stays long (30 s) so every close seen here is an eviction; ``evict_idle_after_s`` is a
fraction of a second so the file runs in seconds.
"""
from __future__ import annotations

import threading
import time

import numpy as np
import pytest
import websockets
from websockets.exceptions import InvalidStatus

from openpi_style_client import OpenpiStyleClient, packb
from policy_server.server.config import ServerConfig
from policy_server.server.server import PolicyServer, ServerThread
from policy_server.server.slots import Slot, admit
from test_server_helpers import TinyTorchPolicy, make_obs, wait_until

pytestmark = pytest.mark.timeout(60)

KEY = "slots-test-key"
ROBOT = "slots-robot-key"
EVICT_S = 0.3


def _cfg(**kw) -> ServerConfig:
    kw.setdefault("evict_idle_after_s", EVICT_S)
    kw.setdefault("idle_timeout_s", 30.0)
    return ServerConfig(port=0, **kw)


def _close_of(client: OpenpiStyleClient) -> tuple[int, str]:
    with pytest.raises(websockets.ConnectionClosed) as info:
        client.ws.recv(timeout=5)
    assert info.value.rcvd is not None, "connection dropped without a close frame"
    return info.value.rcvd.code, info.value.rcvd.reason


def _refused(url: str, key: str) -> bytes:
    with pytest.raises(InvalidStatus) as info:
        OpenpiStyleClient(url, api_key=key)
    assert info.value.response.status_code == 503
    return info.value.response.body


def test_a_newcomer_takes_the_slot_of_the_client_idle_longest():
    policy = TinyTorchPolicy()
    with ServerThread(policy, _cfg(max_clients=2), api_key=KEY) as srv:
        first = OpenpiStyleClient(srv.url, api_key=KEY)
        second = OpenpiStyleClient(srv.url, api_key=KEY)
        body = _refused(srv.url, KEY)  # neither has been idle long enough yet
        assert b"evict_idle_after_s=0.3" in body and b"max_clients=2" in body, body
        time.sleep(EVICT_S + 0.2)
        second.infer(make_obs(policy, 2))  # second is active again; first stays idle
        t0 = time.monotonic()
        third = OpenpiStyleClient(srv.url, api_key=KEY)
        assert time.monotonic() - t0 < 1.0
        code, reason = _close_of(first)
        assert code == 1000 and "evicted" in reason and "evict_idle_after_s" in reason, reason
        assert second.infer(make_obs(policy, 3))["actions"].shape == (10, 7)
        assert third.infer(make_obs(policy, 4))["actions"].shape == (10, 7)
        assert srv.server.evictions == 1 and len(srv.server.sessions) == 2
        for c in (second, third):
            c.close()


def test_eight_idle_clients_give_a_ninth_a_slot_at_once():
    policy = TinyTorchPolicy()
    with ServerThread(policy, _cfg(max_clients=8), api_key=KEY) as srv:
        idle = [OpenpiStyleClient(srv.url, api_key=KEY) for _ in range(8)]
        time.sleep(EVICT_S + 0.2)
        t0 = time.monotonic()
        ninth = OpenpiStyleClient(srv.url, api_key=KEY)
        reply = ninth.infer(make_obs(policy, 9))
        assert time.monotonic() - t0 < 1.0
        assert reply["actions"].shape == (policy.T, policy.D)
        assert srv.server.evictions == 1
        code, reason = _close_of(idle[0])  # the one idle longest
        assert code == 1000 and "evicted" in reason
        ninth.close()


def test_control_frames_do_not_count_as_activity():
    policy = TinyTorchPolicy()
    with ServerThread(policy, _cfg(max_clients=1), api_key=KEY) as srv:
        pinger = OpenpiStyleClient(srv.url, api_key=KEY)
        t0 = time.monotonic()
        while time.monotonic() - t0 < EVICT_S + 0.3:
            assert pinger.send_raw(packb({"__ctrl__": "reset"})) == {"__ack__": "reset"}
            pinger.ws.ping()
            time.sleep(0.05)
        newcomer = OpenpiStyleClient(srv.url, api_key=KEY)
        code, reason = _close_of(pinger)
        assert code == 1000 and "evicted" in reason, reason
        assert newcomer.infer(make_obs(policy, 1))["actions"].shape == (10, 7)
        newcomer.close()


def test_control_frames_alone_do_not_keep_a_connection_past_the_idle_timeout():
    policy = TinyTorchPolicy()
    with ServerThread(policy, _cfg(idle_timeout_s=0.6), api_key=KEY) as srv:
        pinger = OpenpiStyleClient(srv.url, api_key=KEY)
        t0 = time.monotonic()
        with pytest.raises(websockets.ConnectionClosed) as info:
            while time.monotonic() - t0 < 5:
                pinger.send_raw(packb({"__ctrl__": "episode_start"}))
                time.sleep(0.1)
        assert 0.5 <= time.monotonic() - t0 < 2.0
        assert info.value.rcvd is not None and "idle_timeout_s" in info.value.rcvd.reason
        wait_until(lambda: not srv.server.sessions)


def test_an_active_client_is_never_evicted():
    policy = TinyTorchPolicy()
    with ServerThread(policy, _cfg(max_clients=1), api_key=KEY) as srv:
        worker = OpenpiStyleClient(srv.url, api_key=KEY)
        for i in range(8):  # active every 0.1 s, so never idle for EVICT_S
            worker.infer(make_obs(policy, i))
            time.sleep(0.1)
            if i in (4, 7):
                _refused(srv.url, KEY)
        assert srv.server.evictions == 0
        worker.close()


def test_the_robot_holds_a_reserved_slot_no_key_holder_can_take_or_evict():
    policy = TinyTorchPolicy()
    with ServerThread(policy, _cfg(max_clients=1), api_key=KEY, reserved_key=ROBOT) as srv:
        busy = OpenpiStyleClient(srv.url, api_key=KEY)
        robot = OpenpiStyleClient(srv.url, api_key=ROBOT)  # beyond max_clients: reserved
        assert robot.metadata["server"]["reserved_slots"] == 1
        assert robot.infer(make_obs(policy, 0))["actions"].shape == (10, 7)
        busy.infer(make_obs(policy, 1))
        _refused(srv.url, KEY)  # the free-looking reserved slot is not for the API key
        time.sleep(EVICT_S + 0.2)  # now both are idle; the newcomer may evict only `busy`
        newcomer = OpenpiStyleClient(srv.url, api_key=KEY)
        code, reason = _close_of(busy)
        assert code == 1000 and "evicted" in reason
        time.sleep(EVICT_S + 0.2)
        late = OpenpiStyleClient(srv.url, api_key=KEY)  # evicts the idle newcomer, not robot
        _close_of(newcomer)
        assert robot.infer(make_obs(policy, 2))["actions"].shape == (10, 7)
        assert srv.server.evictions == 2
        slots = sorted((s.slot.robot, s.slot.reserved) for s in srv.server.sessions.values())
        assert slots == [(False, False), (True, True)]
        late.close()
        robot.close()


def test_a_robot_key_beyond_the_reserved_slots_is_still_never_evicted():
    policy = TinyTorchPolicy()
    with ServerThread(policy, _cfg(max_clients=1), api_key=KEY, reserved_key=ROBOT) as srv:
        robots = [OpenpiStyleClient(srv.url, api_key=ROBOT) for _ in range(2)]
        time.sleep(EVICT_S + 0.2)
        _refused(srv.url, KEY)  # the second robot connection holds the shared slot
        assert srv.server.evictions == 0
        for r in robots:
            assert r.infer(make_obs(policy, 0))["actions"].shape == (10, 7)
            r.close()


def test_a_wrong_key_is_refused_even_with_a_reserved_key_configured():
    policy = TinyTorchPolicy()
    with ServerThread(policy, _cfg(), api_key=KEY, reserved_key=ROBOT) as srv:
        with pytest.raises(InvalidStatus) as info:
            OpenpiStyleClient(srv.url, api_key="guess")
        assert info.value.response.status_code == 401


def test_the_reserved_key_must_differ_from_the_api_key():
    with pytest.raises(ValueError, match="reserved key .* must differ from the API key"):
        PolicyServer(TinyTorchPolicy(), _cfg(), api_key=KEY, reserved_key=KEY)


def test_connections_admitted_but_not_yet_registered_hold_their_slots():
    # two newcomers arriving close together: the first has passed the handshake checks but
    # its handler has not registered it yet; the second must still see the slot as taken
    pending = [Slot()]
    assert admit([], False, max_clients=2, reserved_slots=1, evict_idle_after_s=EVICT_S,
                 pending=pending).ok
    refused = admit([], False, max_clients=1, reserved_slots=1, evict_idle_after_s=EVICT_S,
                    pending=pending)
    assert not refused.ok and "1 clients connected" in refused.refusal, refused
    robot_pending = [Slot(robot=True, reserved=True)]
    late_robot = admit([], True, max_clients=1, reserved_slots=1, evict_idle_after_s=EVICT_S,
                       pending=robot_pending)
    assert late_robot.ok and not late_robot.reserved  # the reserved slot is taken already


class _HeldForOthers(TinyTorchPolicy):
    """Holds every inference whose prompt is ``held`` inside the policy until ``gate`` opens
    (a key holder's slow request); others run at once."""

    def __init__(self) -> None:
        super().__init__()
        self.gate, self.inside, self._lock = threading.Event(), 0, threading.Lock()

    def infer(self, obs):
        if obs.get("prompt") == "held":
            with self._lock:
                self.inside += 1
            self.gate.wait(20)
        return super().infer(obs)


@pytest.mark.parametrize("inference_threads", [1, 2])
def test_the_robot_is_answered_while_another_clients_inference_runs(inference_threads):
    """The robot's requests have a worker of their own: with the one inference thread held by
    a key holder's request (and with two, both held), the robot still gets its chunks."""
    policy = _HeldForOthers()
    cfg = _cfg(inference_threads=inference_threads)
    with ServerThread(policy, cfg, api_key=KEY, reserved_key=ROBOT) as srv:
        others = [OpenpiStyleClient(srv.url, api_key=KEY) for _ in range(inference_threads)]
        robot = OpenpiStyleClient(srv.url, api_key=ROBOT)
        waiting = [threading.Thread(target=c.infer, args=(make_obs(policy, 9, "held"),))
                   for c in others]
        for t in waiting:
            t.start()
        wait_until(lambda: policy.inside == inference_threads)  # every shared thread is held
        for i in range(3):
            obs = make_obs(policy, i)
            got = robot.infer(obs)
            np.testing.assert_allclose(got["actions"], TinyTorchPolicy().infer(obs)["actions"],
                                       rtol=1e-6, atol=1e-7)
        assert [t.is_alive() for t in waiting] == [True] * inference_threads
        policy.gate.set()
        for t in waiting:
            t.join(10)
        robot.close()
        for c in others:
            c.close()

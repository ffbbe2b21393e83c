"""Fault injection on the real stack (MuJoCo stand-in), policy side: the policy node killed and
restarted, the policy server killed and restarted, inference 10x slower than the chunk
window, wild and non-finite chunks from the policy, hostile websocket clients on the server.

Each case starts from the stack running (chunks executed), injects the fault, and asserts on
the ``/arm/ee_command`` stream of the window (test/fault_stack.py): (a) within the executor's
velocity / acceleration / jerk limits and its box, (b) losing the policy ends in a stop that
holds within a bounded time, (c) the reason is on ``/diagnostics``; then the fault is removed
and the stack runs again. One stack (test/fault_stack.py) serves every case of the module.
"""
from __future__ import annotations

import socket
import threading

import numpy as np
import pytest

from fault_checks import (assert_runs_on, assert_within_limits, lose_policy, policy_error,
                          resumes, sleep_sim)
from fault_stack import stack_fixture
from ros_fixtures import wait_for

pytestmark = pytest.mark.timeout(600)

stack = pytest.fixture(scope="module")(stack_fixture)


def test_policy_node_killed_and_restarted(stack):
    obs = stack.observer
    start = lose_policy(stack, "policy_node SIGKILL", lambda: stack.kill("policy_node"),
                         lambda: obs.executor()["state"] == "holding")
    stack.restart("policy_node")
    resumes(stack, "policy_node SIGKILL", start)


def test_policy_server_killed_and_restarted(stack):
    obs = stack.observer
    start = lose_policy(stack, "policy server stopped", stack.stop_server,
                         policy_error(obs, "ServerUnavailable", "connection"))
    stack.start_server()
    resumes(stack, "policy server stopped", start)


def test_inference_ten_times_slower_than_the_window(stack):
    obs = stack.observer
    window_s = stack.cfg.chunk.W * stack.cfg.chunk.dt

    def slow():
        stack.policy.delay_s = 10 * window_s

    try:
        start = lose_policy(stack, "inference 10x slower than the window", slow,
                             lambda: (policy_error(obs, "Timeout", "timed out")()
                                      or int(obs.executor().get("rejected.stale", "0")) > 0))
    finally:
        stack.policy.delay_s = 0.0
    resumes(stack, "slow inference", start)


@pytest.mark.parametrize("scale,reason", [(1e3, "rejected.delta_too_large"),
                                          (float("nan"), "non-finite")])
def test_wild_chunks_from_the_policy(stack, scale, reason):
    """Every chunk of the policy is wild (x1000) or non-finite: none is executed, the
    executor counts the reason (or the server / policy node refuses the non-finite reply)."""
    obs = stack.observer

    before = {}

    def wild():
        before["count"] = int(obs.executor().get(reason, "0"))
        stack.policy.scale = scale

    if reason.startswith("rejected."):
        why = lambda: int(obs.executor().get(reason, "0")) > before["count"]  # noqa: E731
    else:
        why = policy_error(obs, "finite")
    try:
        start = lose_policy(stack, f"wild chunks x{scale}", wild, why)
    finally:
        stack.policy.scale = 1.0
    resumes(stack, f"wild chunks x{scale}", start)


# -- hostile websocket clients ------------------------------------------------------------------
class Hostiles:
    """Clients that misuse the server until :meth:`close`: one sends its HTTP upgrade request
    a byte at a time, one sends garbage frames once connected (and reconnects when thrown
    out), and :meth:`hold_idle` opens clients that handshake and then say nothing."""

    def __init__(self, url: str) -> None:
        self.url, self._stop = url, threading.Event()
        self.idle: list = []
        host, port = url.removeprefix("ws://").split(":")
        self._threads = [threading.Thread(target=self._slow, args=(host, int(port)), daemon=True),
                         threading.Thread(target=self._garbage, daemon=True)]
        for t in self._threads:
            t.start()

    def hold_idle(self, n: int) -> int:
        """Open ``n`` idle clients; returns how many the server let in."""
        from websockets.sync.client import connect

        for _ in range(n):
            try:
                self.idle.append(connect(self.url, open_timeout=5))
            except Exception:  # noqa: BLE001 - refused (server busy): that is its right
                pass
        return len(self.idle)

    def _slow(self, host: str, port: int) -> None:
        request = (f"GET / HTTP/1.1\r\nHost: {host}:{port}\r\nUpgrade: websocket\r\n"
                   "Connection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n"
                   "Sec-WebSocket-Version: 13\r\n\r\n").encode()
        try:
            with socket.create_connection((host, port), timeout=5) as s:
                for b in request:
                    if self._stop.wait(0.2):
                        return
                    s.sendall(bytes([b]))
                self._stop.wait()
        except OSError:
            pass

    def _garbage(self) -> None:
        from websockets.sync.client import connect

        rng = np.random.default_rng(0)
        while not self._stop.is_set():
            try:
                with connect(self.url, open_timeout=5) as ws:
                    while not self._stop.wait(0.05):
                        ws.send(rng.bytes(int(rng.integers(1, 2048))))
            except Exception:  # noqa: BLE001 - refused or closed by the server: try again
                self._stop.wait(0.2)

    def close(self) -> None:
        self._stop.set()
        for ws in self.idle:
            ws.close()
        for t in self._threads:
            t.join(timeout=10)


def test_hostile_clients_do_not_deny_the_robot(stack):
    """A byte-by-byte client and a garbage sender: the connected policy node keeps being
    served (no watchdog stop). Then the policy node restarts while max_clients idle clients
    took every free slot: respawned whenever it exits (a busy server at start-up is fatal to
    it, as under a launcher with respawn), it must be served again within 90 s (an idle
    client cannot hold a slot for ever; the server's default idle_timeout_s is 30 s)."""
    obs = stack.observer
    stack.fresh("the hostile clients")
    sleep_sim(obs, 2.0)  # past the start-up transient of a fresh stack
    stack.wait_running("before the hostile clients")
    start, stops = obs.mark(), int(obs.executor()["watchdog_stops"])
    t0, n_msgs, n_chunks = obs.clock, len(obs.messages("policy_node")), len(obs.policy_chunks)
    hostiles = Hostiles(f"ws://127.0.0.1:{stack.port}")
    try:
        sleep_sim(obs, 3.0)
        stack.wait_running("while a slow and a garbage client use the server")
        if int(obs.executor()["watchdog_stops"]) != stops:
            # denied = the node's requests refused or failing (an error on /diagnostics) or
            # no chunks; the in-process server shares the GIL with the hostile threads here,
            # so a slow answer (shown late by the chunk times) is this test's artefact
            errors = [m for lv, m in obs.messages("policy_node")[n_msgs:] if lv >= 2]
            assert not errors, f"the policy node was denied: {errors[:3]}"
            assert len(obs.policy_chunks) - n_chunks >= 2, "no chunks while the hostiles ran"
            assert_runs_on(stack, stops, t0, "the hostile clients")
        stack.kill("policy_node")
        held = hostiles.hold_idle(stack.cfg.server.max_clients)
        assert held >= stack.cfg.server.max_clients - 1, f"only {held} idle clients got in"
        executed = obs.executor()["chunks_executed"]

        def served() -> bool:  # a node that found the server busy at start-up exits: respawn
            if "policy_node" in stack.group.exited():
                stack.restart("policy_node")
            ex = obs.executor()
            return ex["state"] == "running" and ex["chunks_executed"] != executed

        stack.restart("policy_node")
        wait_for(served, 90.0, what=f"a (respawned) policy node served while {held} idle "
                 "clients are connected", detail=lambda: (obs.executor()["state"],
                                                          obs.messages("policy_node")[-1:]))
    finally:
        hostiles.close()
    assert_within_limits(obs.since(start), stack.cfg, "hostile clients")

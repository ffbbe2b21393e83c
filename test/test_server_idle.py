"""Idle, slow and silent clients cannot hold the policy server's ``max_clients`` slots.

Real server (:class:`ServerThread` on 127.0.0.1), real websockets clients and a raw TCP
client for the hostile cases (a frame trickled byte by byte, replies never read, a TCP
connection that never starts the handshake). Timeouts are fractions of a second so the file
runs in seconds.
"""
from __future__ import annotations

import base64
import os
import socket
import struct
import time

import numpy as np
import pytest
import websockets
from websockets.exceptions import InvalidStatus

from openpi_style_client import OpenpiStyleClient, packb
from policy_server.server.client import WebsocketClientPolicy
from policy_server.server.config import ClientConfig, ServerConfig
from policy_server.server.server import ServerThread
from test_server_helpers import TinyTorchPolicy, make_obs, wait_until

pytestmark = pytest.mark.timeout(60)

KEY = "idle-test-key"
IDLE_S = 0.4


def _cfg(**kw) -> ServerConfig:
    kw.setdefault("idle_timeout_s", IDLE_S)
    return ServerConfig(port=0, **kw)


class BigReplyPolicy(TinyTorchPolicy):
    """Adds a 2 MiB array to every reply, so a client that does not read fills the socket
    buffers after a few requests."""

    def infer_batch(self, observations):
        out = super().infer_batch(observations)
        for o in out:
            o["blob"] = np.zeros(2 << 20, np.uint8)
        return out


class RawClient:
    """A websocket client written on a bare socket, to misbehave on purpose.

    Does the HTTP upgrade by hand, then writes masked frames as told (optionally one byte at
    a time) and reads server frames only when asked.
    """

    def __init__(self, port: int, api_key: str | None = KEY, rcvbuf: int | None = None,
                 upgrade: bool = True) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        if rcvbuf is not None:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
        self.sock.settimeout(5)
        self.sock.connect(("127.0.0.1", port))
        self._buf = b""
        if upgrade:
            self._upgrade(port, api_key)

    def _upgrade(self, port: int, api_key: str | None) -> None:
        key = base64.b64encode(os.urandom(16)).decode()
        lines = ["GET / HTTP/1.1", f"Host: 127.0.0.1:{port}", "Upgrade: websocket",
                 "Connection: Upgrade", f"Sec-WebSocket-Key: {key}",
                 "Sec-WebSocket-Version: 13"]
        if api_key:
            lines.append(f"Authorization: Api-Key {api_key}")
        self.sock.sendall(("\r\n".join(lines) + "\r\n\r\n").encode())
        while b"\r\n\r\n" not in self._buf:
            chunk = self.sock.recv(4096)
            assert chunk, "server closed during the handshake"
            self._buf += chunk
        head, self._buf = self._buf.split(b"\r\n\r\n", 1)
        assert head.startswith(b"HTTP/1.1 101"), head

    @staticmethod
    def frame(payload: bytes, opcode: int = 0x2) -> bytes:
        mask = os.urandom(4)
        n = len(payload)
        if n < 126:
            head = struct.pack("!BB", 0x80 | opcode, 0x80 | n)
        elif n < 1 << 16:
            head = struct.pack("!BBH", 0x80 | opcode, 0x80 | 126, n)
        else:
            head = struct.pack("!BBQ", 0x80 | opcode, 0x80 | 127, n)
        body = bytes(b ^ mask[i % 4] for i, b in enumerate(payload))
        return head + mask + body

    def _read(self, n: int) -> bytes:
        while len(self._buf) < n:
            chunk = self.sock.recv(65536)
            if not chunk:
                raise ConnectionError("server closed the TCP connection")
            self._buf += chunk
        out, self._buf = self._buf[:n], self._buf[n:]
        return out

    def read_frame(self) -> tuple[int, bytes]:
        b0, b1 = self._read(2)
        n = b1 & 0x7F
        if n == 126:
            n = struct.unpack("!H", self._read(2))[0]
        elif n == 127:
            n = struct.unpack("!Q", self._read(8))[0]
        return b0 & 0x0F, self._read(n)

    def read_close(self) -> tuple[int, str]:
        """Skip data frames up to the server's close frame; return (code, reason)."""
        while True:
            opcode, payload = self.read_frame()
            if opcode == 0x8:
                return struct.unpack("!H", payload[:2])[0], payload[2:].decode()

    def close(self) -> None:
        self.sock.close()


def _close_of(client: OpenpiStyleClient) -> tuple[int, str]:
    with pytest.raises(websockets.ConnectionClosed) as info:
        client.ws.recv(timeout=5)
    assert info.value.rcvd is not None, "connection dropped without a close frame"
    return info.value.rcvd.code, info.value.rcvd.reason


def test_eight_idle_clients_do_not_lock_out_a_ninth():
    policy = TinyTorchPolicy()
    with ServerThread(policy, _cfg(max_clients=8), api_key=KEY) as srv:
        idle = [OpenpiStyleClient(srv.url, api_key=KEY) for _ in range(8)]
        wait_until(lambda: len(srv.server.sessions) == 8)
        # within the grace period the slots are theirs
        with pytest.raises(InvalidStatus) as info:
            OpenpiStyleClient(srv.url, api_key=KEY)
        assert info.value.response.status_code == 503
        # after it every idle client is closed with a reason, and the slots are free
        for client in idle:
            code, reason = _close_of(client)
            assert code == 1000 and "idle" in reason and "idle_timeout_s" in reason, reason
        wait_until(lambda: len(srv.server.sessions) == 0, timeout=5)
        ninth = OpenpiStyleClient(srv.url, api_key=KEY)
        reply = ninth.infer(make_obs(policy, 9))
        assert reply["actions"].shape == (policy.T, policy.D)
        ninth.ws.close()


def test_idle_close_happens_after_the_timeout_not_before():
    policy = TinyTorchPolicy()
    with ServerThread(policy, _cfg(idle_timeout_s=0.6), api_key=KEY) as srv:
        t0 = time.monotonic()
        client = OpenpiStyleClient(srv.url, api_key=KEY)
        code, reason = _close_of(client)
        waited = time.monotonic() - t0
        assert code == 1000 and "0.6" in reason, reason
        assert 0.5 <= waited < 3.0, waited


def test_active_client_is_not_cut_even_when_inference_is_slower_than_the_timeout():
    # inference (0.3 s) + pauses (0.25 s) are each under the 0.4 s timeout; together longer
    policy = TinyTorchPolicy(delay_s=0.3)
    with ServerThread(policy, _cfg(), api_key=KEY) as srv:
        client = OpenpiStyleClient(srv.url, api_key=KEY)
        t0 = time.monotonic()
        n = 0
        while time.monotonic() - t0 < 2.5:  # > 6 idle timeouts of wall time
            reply = client.infer(make_obs(policy, n))
            assert reply["actions"].shape == (policy.T, policy.D)
            n += 1
            time.sleep(0.25)
        assert n >= 4 and srv.server.refusals == 0
        assert len(srv.server.sessions) == 1
        client.ws.close()


def test_remote_backend_reconnects_after_an_idle_close():
    policy = TinyTorchPolicy()
    with ServerThread(policy, _cfg(), api_key=KEY) as srv:
        client = WebsocketClientPolicy(ClientConfig(url=srv.url, api_key_env="", backoff_s=0.01),
                                       api_key=KEY)
        first = client.infer(make_obs(policy, 1))
        time.sleep(IDLE_S * 2.5)  # the server closes the session meanwhile
        wait_until(lambda: len(srv.server.sessions) == 0, timeout=5)
        second = client.infer(make_obs(policy, 1))
        assert client.reconnects == 1
        np.testing.assert_array_equal(first["actions"], second["actions"])
        client.close()


def test_trickled_frame_is_cut_after_the_timeout_and_others_are_served():
    policy = TinyTorchPolicy()
    with ServerThread(policy, _cfg(max_clients=2), api_key=KEY) as srv:
        raw = RawClient(srv.port)
        opcode, _ = raw.read_frame()  # metadata
        assert opcode == 0x2
        frame = RawClient.frame(packb(make_obs(policy, 0)))
        t0 = time.monotonic()
        sent = 0
        other = OpenpiStyleClient(srv.url, api_key=KEY)
        try:
            while sent < len(frame) and time.monotonic() - t0 < 5:
                raw.sock.sendall(frame[sent:sent + 1])
                sent += 1
                if sent % 10 == 0:  # another client keeps being served meanwhile
                    assert other.infer(make_obs(policy, sent))["actions"].shape == (10, 7)
                time.sleep(0.01)
        except (BrokenPipeError, ConnectionResetError):
            pass  # the server cut the trickler while we were still writing
        assert sent < len(frame), "the whole frame went through: nothing was cut"
        code, reason = raw.read_close()
        assert code == 1000 and "idle" in reason
        assert time.monotonic() - t0 < 3.0
        wait_until(lambda: len(srv.server.sessions) == 1, timeout=5)
        raw.close()
        other.ws.close()


def test_client_that_never_reads_replies_is_dropped_and_frees_its_slot():
    policy = BigReplyPolicy()
    cfg = _cfg(max_clients=1, send_timeout_s=0.5, idle_timeout_s=5.0)
    with ServerThread(policy, cfg, api_key=KEY) as srv:
        raw = RawClient(srv.port, rcvbuf=4096)
        frame = RawClient.frame(packb(make_obs(policy, 0)))
        t0 = time.monotonic()
        try:
            for _ in range(12):  # 24 MiB of replies that are never read
                raw.sock.sendall(frame)
        except (BrokenPipeError, ConnectionResetError, TimeoutError):
            pass
        wait_until(lambda: policy.batch_sizes, timeout=5)
        # the server is stuck writing to this client until send_timeout_s, then drops it
        wait_until(lambda: len(srv.server.sessions) == 0, timeout=8)
        assert time.monotonic() - t0 < 8
        other = OpenpiStyleClient(srv.url, api_key=KEY)
        assert other.infer(make_obs(policy, 1))["actions"].shape == (10, 7)
        other.ws.close()
        raw.close()


def test_tcp_connection_without_a_handshake_is_closed_after_handshake_timeout():
    policy = TinyTorchPolicy()
    with ServerThread(policy, _cfg(handshake_timeout_s=0.4), api_key=KEY) as srv:
        silent = RawClient(srv.port, upgrade=False)
        t0 = time.monotonic()
        other = OpenpiStyleClient(srv.url, api_key=KEY)  # served while the silent one waits
        assert other.infer(make_obs(policy, 0))["actions"].shape == (10, 7)
        silent.sock.settimeout(3.0)
        try:
            data = silent.sock.recv(4096)
        except ConnectionResetError:
            data = b""
        assert time.monotonic() - t0 < 3.0
        assert data == b"" or data.startswith(b"HTTP/1.1 4") or data.startswith(b"HTTP/1.1 5")
        silent.close()
        other.ws.close()


@pytest.mark.parametrize("field", ["idle_timeout_s", "handshake_timeout_s", "send_timeout_s"])
def test_timeouts_must_be_positive(field):
    with pytest.raises(ValueError, match=f"server.{field} must be > 0"):
        ServerConfig(**{field: 0.0})

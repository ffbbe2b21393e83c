"""Websocket client implementing :class:`policy_server.policy.Policy` (the ``remote`` backend).

Talks to this project's server and to any openpi server (same wire protocol). Unlike
openpi's client it never retries forever: connecting makes ``1 + connect_retries`` attempts
with exponential back-off, then raises :class:`ServerUnavailableError`. A connection lost
between or during requests (server restarted) is re-opened on the next request and the
request is sent once more (inference has no side effects). A reply slower than
``request_timeout_s`` raises :class:`RequestTimeoutError` and drops the connection.

``wss://`` URLs are verified against ``ca_file`` (or the system trust store); a certificate
that fails verification raises :class:`~policy_server.server.tls.CertificateError` at once
(no retries). A server's idle close (code 1000) is not a refusal: the next request reconnects.

Every result carries ``client_timing`` (``round_trip_ms``, ``encode_ms``, ``decode_ms``) next
to the server's ``server_timing``.
"""
from __future__ import annotations

import collections
import logging
import ssl
import threading
import time
from typing import Any, NoReturn

import numpy as np
import websockets
from websockets.exceptions import InvalidHandshake, InvalidStatus
from websockets.sync.client import ClientConnection, connect

from policy_server.policy import Observation
from policy_server.server.auth import authorization_header, resolve_api_key
from policy_server.server.codec import packb, unpackb
from policy_server.server.config import ClientConfig
from policy_server.server.errors import (AuthError, RemotePolicyError, RequestTimeoutError,
                                         ServerUnavailableError)
from policy_server.server.keymap import KeyMap
from policy_server.server.prompts import text_paths, too_long
from policy_server.server.schema import text_value
from policy_server.server.tls import CertificateError, client_context

__all__ = ["WebsocketClientPolicy", "normalize_url"]

logger = logging.getLogger("policy_server.client")

# close codes after which the server has refused *this request*: do not resend it
_REFUSAL_CODES = {1003, 1007, 1008, 1009, 1011}
_MAX_REPLY_BYTES = 64 * 1024 * 1024
_CLOSE_AFTER_TEXT_S = 0.25  # how long a text reply waits to see whether a close follows
_OURS = "openpi-msgpack-numpy/1"


def normalize_url(url: str) -> str:
    """``host:port`` -> ``ws://host:port``; ``ws://`` / ``wss://`` URLs unchanged."""
    url = url.strip()
    if url.startswith(("ws://", "wss://")):
        return url
    if "://" in url:
        raise ValueError(f"policy server url {url!r}: scheme must be ws:// or wss://")
    return f"ws://{url}"


def _percentile(values: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(values), q)) if values else float("nan")


class WebsocketClientPolicy:
    """Remote policy over the openpi websocket protocol.

    Args:
        config: connection settings (url, timeouts, retries, key map).
        api_key: overrides the key read from ``config.api_key_env``.
        connect_now: connect (with the bounded retries) in the constructor so ``metadata``
            is available at once; False defers it to the first use.

    Raises:
        ValueError: ``ca_file`` set for a ``ws://`` URL.
        policy_server.server.tls.TLSFileError: ``ca_file`` missing or not a PEM certificate.
        ServerUnavailableError: (when ``connect_now``) no server after all retries.
        CertificateError: (when ``connect_now``) the server's TLS certificate failed
            verification against ``ca_file``.
        AuthError: the server refused the API key.
    """

    def __init__(self, config: ClientConfig | None = None, *, api_key: str | None = None,
                 connect_now: bool = True) -> None:
        self._cfg = config or ClientConfig()
        self._url = normalize_url(self._cfg.url)
        self._ssl: ssl.SSLContext | None = None
        if self._url.startswith("wss://"):
            self._ssl = client_context(self._cfg.ca_file)
        elif self._cfg.ca_file:
            raise ValueError(f"client.ca_file {self._cfg.ca_file!r} is set but url "
                             f"{self._url!r} is not TLS; use a wss:// URL or drop ca_file")
        key = resolve_api_key(self._cfg.api_key_env, api_key)
        self._headers = authorization_header(key) if key else None
        self._keymap = KeyMap.parse(self._cfg.key_map)
        self._ws: ClientConnection | None = None
        self._metadata: dict[str, Any] | None = None
        self._text_paths: list[tuple[str, ...]] = []  # the spec's prompts (from metadata)
        self._lock = threading.Lock()
        self.reconnects = 0  # connections lost mid-session and re-opened
        self.connect_failures = 0  # failed connection attempts (each followed by back-off)
        self.round_trips_ms: collections.deque[float] = collections.deque(maxlen=10_000)
        self.last_timing: dict[str, Any] = {}
        if connect_now:
            with self._lock:
                self._ensure_connected()

    # ----------------------------------------------------------------- Policy protocol
    @property
    def metadata(self) -> dict[str, Any]:
        """The server's handshake metadata (connects first if needed)."""
        with self._lock:
            self._ensure_connected()
            assert self._metadata is not None
            return self._metadata

    def infer(self, observation: Observation) -> dict[str, Any]:
        """Send one observation, return the server's reply plus ``client_timing``.

        Raises:
            ValueError: the observation cannot be encoded, lacks a key-mapped key, is
                larger than the server's ``max_frame_bytes`` or has a prompt longer than its
                ``max_prompt_chars`` (nothing is sent; the connection stays open).
            RemotePolicyError: the server refused the request (its reason is included).
            RequestTimeoutError: no reply within ``request_timeout_s``.
            ServerUnavailableError: the server is gone and did not come back within the
                retries.
        """
        with self._lock:
            t0 = time.perf_counter()
            try:
                mapped = self._keymap.apply(observation)
            except KeyError as exc:
                raise ValueError(str(exc.args[0])) from None
            payload = packb(mapped)
            encode_ms = (time.perf_counter() - t0) * 1e3
            reply, rtt_ms = self._round_trip(payload, mapped)
            t1 = time.perf_counter()
            result = self._decode_reply(reply)
            decode_ms = (time.perf_counter() - t1) * 1e3
            timing = {"round_trip_ms": rtt_ms, "encode_ms": encode_ms, "decode_ms": decode_ms}
            result["client_timing"] = timing
            self.round_trips_ms.append(rtt_ms)
            self.last_timing = {"client": timing, "server": result.get("server_timing", {})}
            return result

    def reset(self) -> None:
        """Tell this project's server to reset this client's session (openpi servers have no
        control frames, so nothing is sent to them)."""
        with self._lock:
            self._ensure_connected()
            assert self._metadata is not None
            if self._metadata.get("server", {}).get("protocol") != _OURS:
                return
            reply, _ = self._round_trip(packb({"__ctrl__": "reset"}))
            ack = unpackb(reply)
            if not isinstance(ack, dict) or ack.get("__ack__") != "reset":
                raise RemotePolicyError(f"unexpected reply to reset: {ack!r}")

    # ----------------------------------------------------------------- extras
    def latency_summary(self) -> dict[str, float]:
        """Client-side round trip over the requests so far: count, p50, p99 (ms)."""
        values = list(self.round_trips_ms)
        return {"n": len(values), "p50_ms": _percentile(values, 50),
                "p99_ms": _percentile(values, 99)}

    def close(self) -> None:
        with self._lock:
            self._drop()

    def __enter__(self) -> WebsocketClientPolicy:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ----------------------------------------------------------------- internals
    def _drop(self) -> None:
        if self._ws is not None:
            try:
                self._ws.close()
            except (OSError, websockets.ConnectionClosed):
                pass
            self._ws = None

    def _open_once(self) -> tuple[ClientConnection, dict[str, Any]]:
        timeout = self._cfg.connect_timeout_s
        ws = connect(self._url, open_timeout=timeout, additional_headers=self._headers,
                     compression=None, max_size=_MAX_REPLY_BYTES, close_timeout=1.0,
                     ssl=self._ssl, legacy=True)  # returns the connection itself (we manage its lifetime)
        try:
            first = ws.recv(timeout=timeout)
        except BaseException:
            ws.close()
            raise
        if isinstance(first, str):
            ws.close()
            raise RemotePolicyError(first)
        meta = unpackb(first)
        if not isinstance(meta, dict):
            ws.close()
            raise RemotePolicyError(f"handshake metadata must be a map, got {type(meta).__name__}")
        return ws, meta

    def _ensure_connected(self) -> ClientConnection:
        if self._ws is not None:
            return self._ws
        delay, last = self._cfg.backoff_s, None
        attempts = self._cfg.connect_retries + 1
        for attempt in range(attempts):
            try:
                ws, meta = self._open_once()
                break
            except InvalidStatus as exc:
                status = exc.response.status_code
                body = exc.response.body.decode("utf-8", "replace").strip() if \
                    exc.response.body else ""
                if status == 401:
                    raise AuthError(body or "missing or wrong API key", None) from None
                if status != 503:
                    raise RemotePolicyError(f"HTTP {status} at handshake: {body}") from None
                last = f"HTTP 503 {body}"
            except ssl.SSLCertVerificationError as exc:
                trust = (f"client.ca_file {self._cfg.ca_file!r}" if self._cfg.ca_file
                         else "the system trust store (client.ca_file is not set)")
                raise CertificateError(
                    f"TLS certificate of {self._url} not verified against {trust}: "
                    f"{exc.verify_message or exc.reason}; set client.ca_file "
                    f"(policy.server_ca_file) to the CA that signed the server's "
                    f"certificate") from None
            except (OSError, TimeoutError, InvalidHandshake, websockets.ConnectionClosed) as exc:
                last = f"{type(exc).__name__}: {exc}"
            self.connect_failures += 1
            if attempt + 1 < attempts:
                time.sleep(delay)
                delay = min(2 * delay if delay > 0 else self._cfg.backoff_max_s,
                            self._cfg.backoff_max_s)
        else:
            raise ServerUnavailableError(
                f"no policy server at {self._url} after {attempts} attempts "
                f"(connect_retries={self._cfg.connect_retries}); last error: {last}")
        self._check_same_policy(meta)
        spec = meta.get("observation_spec")
        try:  # the prompts' key paths, once per connection (the spec is fixed)
            paths = text_paths(spec) if isinstance(spec, dict) else []
        except (ValueError, KeyError, TypeError):  # a spec this client cannot read
            paths = []
        self._ws, self._metadata, self._text_paths = ws, meta, paths
        return ws

    def _check_prompts(self, obs: dict[str, Any]) -> None:
        """Refuse, before sending, a prompt over the server's ``max_prompt_chars`` (the
        server would refuse it with the same line), in any text form the server accepts."""
        limit = (self._metadata or {}).get("server", {}).get("max_prompt_chars")
        if limit is None or not self._text_paths:
            return
        texts = []
        for path in self._text_paths:
            node: Any = obs
            for key in path:
                node = node.get(key) if isinstance(node, dict) else None
            name = "/".join(path)
            try:
                texts.append((name, text_value(name, node)))
            except ValueError:  # missing or not text: the server names what is wrong
                pass
        refusal = too_long(texts, limit)
        if refusal is not None:
            raise ValueError(refusal)

    def _check_same_policy(self, meta: dict[str, Any]) -> None:
        if self._metadata is None:
            return
        for key in ("action_spec", "observation_spec"):
            if self._metadata.get(key) != meta.get(key):
                raise RemotePolicyError(f"the server came back with a different {key} "
                                        f"(another checkpoint?); refusing to mix chunks")

    def _round_trip(self, payload: bytes, obs: dict[str, Any] | None = None
                    ) -> tuple[bytes, float]:
        """Send one frame and return the binary reply and the round trip, ms. Before
        sending, the frame is checked against the server's ``max_frame_bytes`` and the
        observation ``obs`` (if given) against its ``max_prompt_chars`` (ValueError)."""
        for attempt in (0, 1):
            ws = self._ensure_connected()
            limit = (self._metadata or {}).get("server", {}).get("max_frame_bytes")
            if limit is not None and len(payload) > limit:
                raise ValueError(f"observation frame is {len(payload)} bytes, over the "
                                 f"server's max_frame_bytes={limit}; send smaller images")
            if obs is not None:
                self._check_prompts(obs)
            t0 = time.perf_counter()
            try:
                ws.send(payload)
                reply = ws.recv(timeout=self._cfg.request_timeout_s)
            except TimeoutError:
                self._drop()
                raise RequestTimeoutError(f"no reply from {self._url} within "
                                          f"{self._cfg.request_timeout_s} s") from None
            except websockets.ConnectionClosed as exc:
                self._drop()
                if exc.rcvd is not None and exc.rcvd.code in _REFUSAL_CODES:
                    raise RemotePolicyError(exc.rcvd.reason or "connection closed",
                                            exc.rcvd.code) from None
                if attempt == 0:
                    logger.warning("connection to %s lost (%s); reconnecting", self._url, exc)
                    self.reconnects += 1
                    continue
                raise ServerUnavailableError(f"connection to {self._url} lost twice in one "
                                             f"request: {exc}") from None
            except OSError as exc:
                self._drop()
                if attempt == 0:
                    self.reconnects += 1
                    continue
                raise ServerUnavailableError(f"{self._url}: {exc}") from None
            rtt_ms = (time.perf_counter() - t0) * 1e3
            if isinstance(reply, str):
                self._refused(ws, reply)
            return reply, rtt_ms
        raise AssertionError("unreachable")

    def _refused(self, ws: ClientConnection, reason: str) -> NoReturn:
        """A text reply is a refusal: raise it. The connection is dropped only when the
        server closes it after the text (a fatal refusal); a refusal of this one request
        (e.g. a prompt over ``max_prompt_chars``) keeps it open for the next request."""
        try:
            extra = ws.recv(timeout=_CLOSE_AFTER_TEXT_S)
        except TimeoutError:  # nothing follows: the connection stays open
            raise RemotePolicyError(reason) from None
        except websockets.ConnectionClosed as exc:
            self._drop()
            raise RemotePolicyError(reason, exc.rcvd.code if exc.rcvd is not None
                                    else None) from None
        self._drop()  # a frame nobody asked for: the conversation is out of step
        raise RemotePolicyError(f"{reason} (then an unexpected {type(extra).__name__} frame)")

    def _decode_reply(self, reply: bytes) -> dict[str, Any]:
        result = unpackb(reply)
        key = self._cfg.action_key
        if not isinstance(result, dict) or key not in result:
            got = sorted(result) if isinstance(result, dict) else type(result).__name__
            raise RemotePolicyError(f"reply has no {key!r} (got {got}); set client.action_key")
        actions = np.asarray(result.pop(key))
        spec = (self._metadata or {}).get("action_spec")
        if actions.ndim != 2 or (spec and tuple(actions.shape) != (spec["T"], spec["D"])):
            want = f"({spec['T']}, {spec['D']})" if spec else "(T, D)"
            raise RemotePolicyError(f"reply actions have shape {actions.shape}, expected {want}")
        result["actions"] = actions
        return result

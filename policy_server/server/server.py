"""openpi-compatible websocket policy server (asyncio, ``websockets``), safe by default.

Protocol (what openpi's ``WebsocketClientPolicy`` expects):
1. HTTP upgrade; ``GET /healthz`` answers ``200 OK`` instead. When an API key is configured,
   ``Authorization: Api-Key <key>`` is checked here (constant time); a wrong or missing key
   gets HTTP 401 and the client never sends a frame.
2. The server sends the policy metadata as one binary msgpack frame (``variant``,
   ``action_spec``, ``observation_spec``, plus a ``server`` block with the limits).
3. Each client frame is one msgpack-numpy observation; each reply one msgpack-numpy dict:
   the policy's result (``actions`` T x D, ``policy_timing``) plus ``server_timing``
   (``infer_ms``, ``queue_ms``, ``decode_ms``, ``batch_size``, ``prev_total_ms``).
   ``{"__ctrl__": "reset" | "episode_start" | "episode_end"}`` frames are acknowledged with
   ``{"__ack__": <ctrl>}`` and reset only this client's session record.
4. A bad frame (malformed msgpack, refused dtype, schema mismatch, failed inference) gets one
   text frame with a short reason, then close 1011; a frame over ``max_frame_bytes`` is
   refused by the websocket layer with close 1009 before it is buffered. Other clients are
   unaffected.
5. Time bounds, so no client can hold a ``max_clients`` slot without using it: a connection
   that completes no frame within ``idle_timeout_s`` (after the handshake or its last reply)
   is closed with code 1000 and a reason naming the setting; the handshake (TLS included)
   must finish within ``handshake_timeout_s``; a reply that cannot be written within
   ``send_timeout_s`` (a client that does not read) drops the connection.

With ``tls_cert_file`` / ``tls_key_file`` the server speaks ``wss://`` only.

Inference runs on worker threads (:class:`InferenceEngine`), never on the event loop.
"""
from __future__ import annotations

import asyncio
import http
import itertools
import logging
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import websockets
from websockets.asyncio.server import Request, Response, Server, ServerConnection, serve
from websockets.frames import CloseCode

from policy_server.policy import Policy
from policy_server.server.auth import key_matches
from policy_server.server.codec import packb, unpackb
from policy_server.server.config import ServerConfig
from policy_server.server.engine import InferenceEngine
from policy_server.server.errors import CodecError, SchemaError
from policy_server.server.schema import check_observation, validate_spec, with_text_forms
from policy_server.server.tls import server_context

__all__ = ["PolicyServer", "ServerThread", "PROTOCOL", "CTRL_KEY"]

PROTOCOL = "openpi-msgpack-numpy/1"
CTRL_KEY = "__ctrl__"
CTRL_COMMANDS = ("reset", "episode_start", "episode_end")
IDLE_CLOSE_CODE = CloseCode.NORMAL_CLOSURE  # not a refusal: clients reconnect on next request
_CLOSE_TIMEOUT_S = 1.0  # a peer that ignores our close frame is dropped after this long
# frames buffered per connection; the protocol is request/reply, so a client never needs
# more, and memory stays bounded by max_clients * _MAX_QUEUE * max_frame_bytes
_MAX_QUEUE = 2

logger = logging.getLogger("policy_server.server")


@dataclass
class ClientSession:
    """Per-connection state (never shared between clients)."""

    client_id: int
    remote: str
    requests: int = 0
    prev_total_ms: float | None = None
    episode: dict[str, Any] = field(default_factory=dict)


def _close_reason(text: str) -> str:
    return text.encode("utf-8")[:120].decode("utf-8", "ignore")


class PolicyServer:
    """Serve one :class:`Policy` to many clients over the openpi websocket protocol.

    Args:
        policy: the policy; its ``metadata`` must carry an ``observation_spec``.
        config: limits, batching, timeouts, TLS and binding (``host`` defaults to 127.0.0.1).
        api_key: key clients must present (None: no authentication).

    Raises:
        SchemaError: the policy's ``observation_spec`` is missing or malformed.
        policy_server.server.tls.TLSFileError: a TLS certificate or key file is missing or
            unusable (checked here, before anything starts).
    """

    def __init__(self, policy: Policy, config: ServerConfig | None = None,
                 api_key: str | None = None) -> None:
        self._policy = policy
        self._cfg = config or ServerConfig()
        self._api_key = api_key or None
        self._ssl = (server_context(self._cfg.tls_cert_file, self._cfg.tls_key_file)
                     if self._cfg.tls else None)
        meta = dict(policy.metadata)
        if "observation_spec" not in meta:
            raise SchemaError("policy metadata has no 'observation_spec'; the server checks "
                              "every observation against it and cannot serve without one")
        validate_spec(meta["observation_spec"])
        self._spec = meta["observation_spec"]
        meta["observation_spec"] = with_text_forms(self._spec)  # names the accepted prompt forms
        meta["server"] = {
            "protocol": PROTOCOL,
            "max_frame_bytes": self._cfg.max_frame_bytes,
            "max_batch": self._cfg.max_batch,
            "auth": self._api_key is not None,
            "idle_timeout_s": self._cfg.idle_timeout_s,
        }
        self._metadata_frame = packb(meta)
        self._ids = itertools.count(1)
        self._sessions: dict[int, ClientSession] = {}
        self._engine = InferenceEngine(policy, self._cfg.inference_threads, self._cfg.max_batch,
                                       self._cfg.max_wait_ms / 1e3,
                                       max_waiting=lambda: len(self._sessions))
        self._server: Server | None = None
        self.refusals = 0  # frames refused since start (for tests and logs)
        self.accepted = 0  # websocket connections that passed the handshake checks

    @property
    def port(self) -> int:
        """The bound TCP port (after :meth:`start`)."""
        if self._server is None:
            raise RuntimeError("PolicyServer.port: the server is not started")
        return self._server.sockets[0].getsockname()[1]

    @property
    def scheme(self) -> str:
        """``wss`` with TLS configured, else ``ws``."""
        return "wss" if self._ssl is not None else "ws"

    @property
    def engine(self) -> InferenceEngine:
        return self._engine

    @property
    def sessions(self) -> dict[int, ClientSession]:
        return self._sessions

    async def start(self) -> None:
        """Bind and start accepting connections."""
        await self._engine.start()
        self._server = await serve(
            self._handler, self._cfg.host, self._cfg.port,
            process_request=self._process_request, max_size=self._cfg.max_frame_bytes,
            compression=None, close_timeout=_CLOSE_TIMEOUT_S, max_queue=_MAX_QUEUE,
            open_timeout=self._cfg.handshake_timeout_s, ssl=self._ssl)
        logger.info("policy server on %s://%s:%d (auth %s, max_batch %d, idle timeout %g s)",
                    self.scheme, self._cfg.host, self.port,
                    "on" if self._api_key else "off", self._cfg.max_batch,
                    self._cfg.idle_timeout_s)

    async def close(self) -> None:
        """Close every connection (1001 going away) and stop the workers."""
        if self._server is not None:
            self._server.close()
            await self._server.wait_closed()
        await self._engine.stop()

    async def serve_forever(self) -> None:
        await self.start()
        try:
            await asyncio.Future()
        finally:
            await self.close()

    def _process_request(self, connection: ServerConnection, request: Request) -> Response | None:
        if request.path == "/healthz":
            return connection.respond(http.HTTPStatus.OK, "OK\n")
        if self._api_key is not None and not key_matches(
                request.headers.get("Authorization"), self._api_key):
            logger.warning("refused %s: missing or wrong API key", connection.remote_address)
            return connection.respond(http.HTTPStatus.UNAUTHORIZED,
                                      "missing or wrong API key; send "
                                      "'Authorization: Api-Key <key>'\n")
        if len(self._sessions) >= self._cfg.max_clients:
            return connection.respond(http.HTTPStatus.SERVICE_UNAVAILABLE,
                                      f"server busy: {len(self._sessions)} clients connected "
                                      f"(max_clients={self._cfg.max_clients})\n")
        return None

    async def _send(self, ws: ServerConnection, data: str | bytes) -> None:
        """Send one frame within ``send_timeout_s``; on expiry (a client that does not read)
        abort the connection and raise ``ConnectionClosed``."""
        try:
            async with asyncio.timeout(self._cfg.send_timeout_s):
                await ws.send(data)
        except TimeoutError:
            logger.warning("%s: reply not taken within send_timeout_s=%g s; dropping it",
                           ws.remote_address, self._cfg.send_timeout_s)
            ws.transport.abort()
            await ws.wait_closed()
            raise websockets.ConnectionClosedError(None, None) from None

    async def _close(self, ws: ServerConnection, code: int, reason: str) -> None:
        """Close handshake bounded by the close timeout (a peer whose socket is full cannot
        even take the close frame): then the connection is aborted."""
        try:
            async with asyncio.timeout(_CLOSE_TIMEOUT_S):
                await ws.close(code, _close_reason(reason))
        except TimeoutError:
            ws.transport.abort()

    async def _refuse(self, ws: ServerConnection, session: ClientSession, reason: str) -> None:
        self.refusals += 1
        logger.warning("client %d (%s) refused: %s", session.client_id, session.remote, reason)
        try:
            await self._send(ws, reason)
            await self._close(ws, CloseCode.INTERNAL_ERROR, reason)
        except websockets.ConnectionClosed:
            pass

    async def _next_frame(self, ws: ServerConnection) -> str | bytes | None:
        """The client's next complete frame, or None when none completed within
        ``idle_timeout_s`` (``recv`` is cancel-safe)."""
        try:
            async with asyncio.timeout(self._cfg.idle_timeout_s):
                return await ws.recv()
        except TimeoutError:
            return None

    async def _handler(self, ws: ServerConnection) -> None:
        session = ClientSession(next(self._ids), str(ws.remote_address))
        self.accepted += 1
        self._sessions[session.client_id] = session
        try:
            await self._send(ws, self._metadata_frame)
            while (message := await self._next_frame(ws)) is not None:
                reply = await self._answer(message, session)
                if isinstance(reply, str):
                    await self._refuse(ws, session, reply)
                    return
                frame, t_start = reply
                await self._send(ws, frame)
                if t_start is not None:  # an inference (not a control ack)
                    session.prev_total_ms = (time.perf_counter() - t_start) * 1e3
            reason = (f"idle: no frame for {self._cfg.idle_timeout_s:g} s "
                      f"(server idle_timeout_s); reconnect to continue")
            logger.info("client %d (%s) closed: %s", session.client_id, session.remote, reason)
            await self._close(ws, IDLE_CLOSE_CODE, reason)
        except websockets.ConnectionClosed as exc:
            logger.info("client %d closed: %s", session.client_id, exc)
        finally:
            self._sessions.pop(session.client_id, None)

    async def _answer(self, message: str | bytes,
                      session: ClientSession) -> tuple[bytes, float | None] | str:
        """One request -> (reply frame, start time or None for a control ack), or a short
        refusal reason."""
        t0 = time.perf_counter()
        if isinstance(message, str):
            return "expected a binary msgpack frame, got a text frame"
        try:
            obs = unpackb(message)
        except CodecError as exc:
            return f"bad frame: {exc}"
        if isinstance(obs, dict) and CTRL_KEY in obs:
            return self._control(obs, session)
        try:
            obs = check_observation(obs, self._spec, allow_extra=self._cfg.allow_extra_keys,
                                    reject_nonfinite=self._cfg.reject_nonfinite)
        except SchemaError as exc:
            return f"bad observation: {exc}"
        decode_ms = (time.perf_counter() - t0) * 1e3
        try:
            result, timing = await self._engine.infer(obs)
        except Exception as exc:  # the policy's failure: log it here, tell the client briefly
            logger.error("client %d: inference failed", session.client_id, exc_info=True)
            return f"inference failed ({type(exc).__name__})"
        if not isinstance(result, dict) or "actions" not in result:
            return "inference failed (policy returned no 'actions')"
        reply = dict(result)
        reply["server_timing"] = {"infer_ms": timing.infer_ms, "queue_ms": timing.queue_ms,
                                  "decode_ms": decode_ms, "batch_size": timing.batch_size}
        if session.prev_total_ms is not None:
            reply["server_timing"]["prev_total_ms"] = session.prev_total_ms
        try:
            frame = packb(reply)
        except CodecError as exc:
            logger.error("client %d: result not encodable: %s", session.client_id, exc)
            return "inference failed (result could not be encoded)"
        session.requests += 1
        return frame, t0

    def _control(self, msg: dict, session: ClientSession) -> tuple[bytes, None] | str:
        cmd = msg[CTRL_KEY]
        if cmd not in CTRL_COMMANDS:
            return f"unknown control command {cmd!r}; allowed: {list(CTRL_COMMANDS)}"
        session.requests = 0
        session.prev_total_ms = None
        session.episode = {str(k): v for k, v in msg.items() if k != CTRL_KEY
                           and isinstance(v, (str, int, float, bool))}
        return packb({"__ack__": cmd}), None


class ServerThread:
    """Run a :class:`PolicyServer` on its own event loop in a background thread.

    Used by tests, benchmarks and embedding; ``hermite-vla serve`` runs the loop in the main
    thread instead. Use as a context manager, or call :meth:`start` / :meth:`stop`.
    """

    def __init__(self, policy: Policy, config: ServerConfig | None = None,
                 api_key: str | None = None) -> None:
        self.server = PolicyServer(policy, config, api_key)
        self._cfg = config or ServerConfig()
        self._thread: threading.Thread | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Event | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self.port = 0

    @property
    def url(self) -> str:
        """``ws://host:port``, or ``wss://`` with TLS configured."""
        return f"{self.server.scheme}://{self._cfg.host}:{self.port}"

    def start(self, timeout_s: float = 10.0) -> ServerThread:
        self._thread = threading.Thread(target=self._run, name="policy-server", daemon=True)
        self._thread.start()
        if not self._ready.wait(timeout_s):
            raise TimeoutError(f"policy server did not start within {timeout_s} s")
        if self._error is not None:
            raise self._error
        return self

    def _run(self) -> None:
        asyncio.run(self._main())

    async def _main(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._stop = asyncio.Event()
        try:
            await self.server.start()
        except OSError as exc:
            self._error = exc
            self._ready.set()
            await self.server.close()
            return
        self.port = self.server.port
        self._ready.set()
        await self._stop.wait()
        await self.server.close()

    def stop(self, timeout_s: float = 10.0) -> None:
        if self._thread is None:
            return
        if self._loop is not None and self._stop is not None:
            self._loop.call_soon_threadsafe(self._stop.set)
        self._thread.join(timeout_s)
        self._thread = None

    def __enter__(self) -> ServerThread:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

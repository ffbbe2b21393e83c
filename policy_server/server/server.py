"""openpi-compatible websocket policy server (asyncio, ``websockets``), safe by default.

Protocol (what openpi's ``WebsocketClientPolicy`` expects):
1. HTTP upgrade; ``GET /healthz`` answers ``200 OK`` instead. When an API key is configured,
   ``Authorization: Api-Key <key>`` is checked here (constant time); a wrong or missing key
   gets HTTP 401 and the client never sends a frame. The robot's reserved key (when
   configured) is accepted in its place and gets a reserved slot (:mod:`.slots`). With every
   slot taken, the client idle longest gives up its slot if idle for more than
   ``evict_idle_after_s`` (close 1000 with a reason); else the newcomer gets HTTP 503.
2. The server sends the policy metadata as one binary msgpack frame (``variant``,
   ``action_spec``, ``observation_spec``, plus a ``server`` block with the limits).
3. Each client frame is one msgpack-numpy observation; each reply one msgpack-numpy dict:
   the policy's result (``actions`` T x D, ``policy_timing``) plus ``server_timing``
   (``infer_ms``, ``queue_ms``, ``decode_ms``, ``batch_size``, ``prev_total_ms``).
   ``{"__ctrl__": "reset" | "episode_start" | "episode_end"}`` frames are acknowledged with
   ``{"__ack__": <ctrl>}`` and reset only this client's session record (other keys of a
   control frame must hold a str, int, float or bool); they are not activity (idle time
   keeps counting). A prompt longer than ``max_prompt_chars`` gets one text frame naming the
   limit and the length, and the connection stays open. An unseen prompt is embedded on a
   worker of its own (:mod:`.prompts`) before its request joins the inference queue, so
   requests with known prompts never wait for the text encoder.
4. A bad frame (malformed msgpack, refused dtype, schema mismatch, failed inference) gets one
   text frame with a short reason, then close 1011; a frame over ``max_frame_bytes`` is
   refused by the websocket layer with close 1009 before it is buffered. Other clients are
   unaffected.
5. Time bounds, so no client can hold a ``max_clients`` slot without using it: a connection
   that completes no inference within ``idle_timeout_s`` (after the handshake or its last
   reply) is closed with code 1000 and a reason naming the setting; the handshake (TLS included)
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
import weakref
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
from policy_server.server.prompts import (PromptWorker, apply_prompt_settings, text_paths,
                                          text_values, too_long)
from policy_server.server.schema import check_observation, validate_spec, with_text_forms
from policy_server.server.slots import Slot, admit
from policy_server.server.tls import server_context

__all__ = ["PolicyServer", "ServerThread", "PROTOCOL", "CTRL_KEY"]

PROTOCOL = "openpi-msgpack-numpy/1"
CTRL_KEY = "__ctrl__"
CTRL_COMMANDS = ("reset", "episode_start", "episode_end")
IDLE_CLOSE_CODE = CloseCode.NORMAL_CLOSURE  # not a refusal: clients reconnect on next request
EVICT_CLOSE_CODE = CloseCode.NORMAL_CLOSURE  # likewise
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
    slot: Slot = field(default_factory=Slot)
    ws: ServerConnection | None = field(default=None, repr=False)


@dataclass(frozen=True)
class Refusal:
    """A request's refusal: the reason sent as one text frame; ``fatal`` closes the
    connection after it (1011), else the connection stays open for the next request."""

    reason: str
    fatal: bool = True


def _close_reason(text: str) -> str:
    return text.encode("utf-8")[:120].decode("utf-8", "ignore")


class PolicyServer:
    """Serve one :class:`Policy` to many clients over the openpi websocket protocol.

    Args:
        policy: the policy; its ``metadata`` must carry an ``observation_spec``.
        config: limits, batching, timeouts, TLS and binding (``host`` defaults to 127.0.0.1);
            its prompt-cache settings are applied to this process's embedding cache, and
            the ``persist_prompts`` not embedded yet are embedded here (before serving).
        api_key: key clients must present (None: no authentication).
        reserved_key: the robot's key (None: no reserved slot): accepted in place of the API
            key, it gets one of ``reserved_slots`` slots and is never evicted.

    Raises:
        ValueError: ``reserved_key`` equals ``api_key`` (every client would be the robot).
        SchemaError: the policy's ``observation_spec`` is missing or malformed.
        policy_server.server.tls.TLSFileError: a TLS certificate or key file is missing or
            unusable (checked here, before anything starts).
        RuntimeError: the policy's text encoder cannot embed the ``persist_prompts``.
    """

    def __init__(self, policy: Policy, config: ServerConfig | None = None,
                 api_key: str | None = None, reserved_key: str | None = None) -> None:
        self._policy = policy
        self._cfg = config or ServerConfig()
        self._api_key = api_key or None
        self._reserved_key = reserved_key or None
        if self._reserved_key is not None and self._reserved_key == self._api_key:
            raise ValueError(f"the reserved key (${self._cfg.reserved_key_env}) must differ "
                             f"from the API key (${self._cfg.api_key_env}); otherwise every "
                             f"client holding the API key could take the robot's slot")
        self._ssl = (server_context(self._cfg.tls_cert_file, self._cfg.tls_key_file)
                     if self._cfg.tls else None)
        meta = dict(policy.metadata)
        if "observation_spec" not in meta:
            raise SchemaError("policy metadata has no 'observation_spec'; the server checks "
                              "every observation against it and cannot serve without one")
        validate_spec(meta["observation_spec"])
        self._spec = meta["observation_spec"]
        self._text_paths = text_paths(self._spec)
        meta["observation_spec"] = with_text_forms(self._spec)  # names the accepted prompt forms
        meta["server"] = {
            "protocol": PROTOCOL,
            "max_frame_bytes": self._cfg.max_frame_bytes,
            "max_batch": self._cfg.max_batch,
            "auth": self._api_key is not None,
            "idle_timeout_s": self._cfg.idle_timeout_s,
            "evict_idle_after_s": self._cfg.evict_idle_after_s,
            "max_prompt_chars": self._cfg.max_prompt_chars,
            "reserved_slots": self._cfg.reserved_slots if self._reserved_key else 0,
        }
        self._metadata_frame = packb(meta)
        self._ids = itertools.count(1)
        self._sessions: dict[int, ClientSession] = {}
        self._engine = InferenceEngine(policy, self._cfg.inference_threads, self._cfg.max_batch,
                                       self._cfg.max_wait_ms / 1e3,
                                       max_waiting=lambda: len(self._sessions),
                                       robot_lane=self._reserved_key is not None)
        apply_prompt_settings(policy, self._cfg)
        self._prompts = PromptWorker(policy)
        # handshake decisions, read by the handler (weak: a failed handshake leaves nothing)
        self._admitted: weakref.WeakKeyDictionary[ServerConnection, Slot] = \
            weakref.WeakKeyDictionary()
        self._closing: set[asyncio.Task] = set()
        self._server: Server | None = None
        self.refusals = 0  # frames refused since start (for tests and logs)
        self.accepted = 0  # websocket connections that passed the handshake checks
        self.evictions = 0  # idle connections closed to make room for a newcomer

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

    @property
    def prompt_worker(self) -> PromptWorker:
        return self._prompts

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
        self._prompts.stop()

    async def serve_forever(self) -> None:
        await self.start()
        try:
            await asyncio.Future()
        finally:
            await self.close()

    def _process_request(self, connection: ServerConnection, request: Request) -> Response | None:
        if request.path == "/healthz":
            return connection.respond(http.HTTPStatus.OK, "OK\n")
        header = request.headers.get("Authorization")
        robot = self._reserved_key is not None and key_matches(header, self._reserved_key)
        if not robot and self._api_key is not None and not key_matches(header, self._api_key):
            logger.warning("refused %s: missing or wrong API key", connection.remote_address)
            return connection.respond(http.HTTPStatus.UNAUTHORIZED,
                                      "missing or wrong API key; send "
                                      "'Authorization: Api-Key <key>'\n")
        decision = admit(self._sessions.values(), robot, self._cfg.max_clients,
                         self._cfg.reserved_slots if self._reserved_key else 0,
                         self._cfg.evict_idle_after_s, pending=list(self._admitted.values()))
        if not decision.ok:
            return connection.respond(http.HTTPStatus.SERVICE_UNAVAILABLE,
                                      decision.refusal + "\n")
        if decision.evict is not None:
            self._evict(decision.evict)
        self._admitted[connection] = Slot(robot=robot, reserved=decision.reserved)
        return None

    def _evict(self, session: ClientSession) -> None:
        """Free ``session``'s slot at once and close its connection with a reason."""
        idle = session.slot.idle_s(time.monotonic())
        reason = (f"evicted: idle {idle:.0f} s while a new client needed a slot (server "
                  f"evict_idle_after_s={self._cfg.evict_idle_after_s:g} s, max_clients="
                  f"{self._cfg.max_clients}); reconnect to continue")
        self._sessions.pop(session.client_id, None)
        self.evictions += 1
        logger.info("client %d (%s) %s", session.client_id, session.remote, reason)
        if session.ws is not None:
            task = asyncio.get_running_loop().create_task(
                self._close(session.ws, EVICT_CLOSE_CODE, reason))
            self._closing.add(task)
            task.add_done_callback(self._closing.discard)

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

    async def _refuse(self, ws: ServerConnection, session: ClientSession,
                      refusal: Refusal) -> None:
        """Send the reason as one text frame; a fatal refusal then closes with 1011."""
        self.refusals += 1
        reason = refusal.reason
        logger.warning("client %d (%s) refused: %s", session.client_id, session.remote,
                       reason[:300])
        try:
            await self._send(ws, reason)
            if refusal.fatal:
                await self._close(ws, CloseCode.INTERNAL_ERROR, reason)
        except websockets.ConnectionClosed:
            if not refusal.fatal:
                raise

    async def _next_frame(self, ws: ServerConnection,
                          session: ClientSession) -> str | bytes | None:
        """The client's next complete frame, or None when it did no inference for
        ``idle_timeout_s`` (counted from its last reply; ``recv`` is cancel-safe)."""
        remaining = session.slot.last_active + self._cfg.idle_timeout_s - time.monotonic()
        try:
            async with asyncio.timeout(max(remaining, 0.0)):
                return await ws.recv()
        except TimeoutError:
            return None

    async def _handler(self, ws: ServerConnection) -> None:
        session = ClientSession(next(self._ids), str(ws.remote_address),
                                slot=self._admitted.pop(ws, None) or Slot(), ws=ws)
        self.accepted += 1
        self._sessions[session.client_id] = session
        try:
            await self._send(ws, self._metadata_frame)
            session.slot.last_active = time.monotonic()
            while (message := await self._next_frame(ws, session)) is not None:
                session.slot.busy = True
                try:
                    reply = await self._answer_safely(message, session)
                    if isinstance(reply, Refusal):
                        await self._refuse(ws, session, reply)
                        if reply.fatal:
                            return
                        continue
                    frame, t_start = reply
                    await self._send(ws, frame)
                finally:
                    session.slot.busy = False
                if t_start is not None:  # an inference (not a control ack)
                    session.prev_total_ms = (time.perf_counter() - t_start) * 1e3
                    session.slot.last_active = time.monotonic()
            reason = (f"idle: no inference for {self._cfg.idle_timeout_s:g} s "
                      f"(server idle_timeout_s); reconnect to continue")
            logger.info("client %d (%s) closed: %s", session.client_id, session.remote, reason)
            await self._close(ws, IDLE_CLOSE_CODE, reason)
        except websockets.ConnectionClosed as exc:
            logger.info("client %d closed: %s", session.client_id, exc)
        finally:
            self._sessions.pop(session.client_id, None)

    async def _answer_safely(self, message: str | bytes, session: ClientSession
                             ) -> tuple[bytes, float | None] | Refusal:
        """:meth:`_answer`, with a server bug refused with a reason (traceback logged)
        instead of an empty close."""
        try:
            return await self._answer(message, session)
        except Exception as exc:
            logger.error("client %d: internal error answering a frame", session.client_id,
                         exc_info=True)
            return Refusal(f"internal server error ({type(exc).__name__})")

    async def _answer(self, message: str | bytes,
                      session: ClientSession) -> tuple[bytes, float | None] | Refusal:
        """One request -> (reply frame, start time or None for a control ack), or a
        refusal."""
        t0 = time.perf_counter()
        if isinstance(message, str):
            return Refusal("expected a binary msgpack frame, got a text frame")
        try:
            obs = unpackb(message)
        except CodecError as exc:
            return Refusal(f"bad frame: {exc}")
        if isinstance(obs, dict) and CTRL_KEY in obs:
            return self._control(obs, session)
        try:
            obs = check_observation(obs, self._spec, allow_extra=self._cfg.allow_extra_keys,
                                    reject_nonfinite=self._cfg.reject_nonfinite)
        except SchemaError as exc:
            return Refusal(f"bad observation: {exc}")
        texts = text_values(obs, self._text_paths)
        long_text = too_long(texts, self._cfg.max_prompt_chars)
        if long_text is not None:
            return Refusal(long_text, fatal=False)
        decode_ms = (time.perf_counter() - t0) * 1e3
        try:
            prompt_ms = await self._prompts.prepare([text for _, text in texts])
        except Exception as exc:  # the policy's text encoder failed
            logger.error("client %d: prompt encoding failed", session.client_id, exc_info=True)
            return Refusal(f"prompt encoding failed ({type(exc).__name__})")
        try:
            result, timing = await self._engine.infer(obs, robot=session.slot.robot)
        except Exception as exc:  # the policy's failure: log it here, tell the client briefly
            logger.error("client %d: inference failed", session.client_id, exc_info=True)
            return Refusal(f"inference failed ({type(exc).__name__})")
        if not isinstance(result, dict) or "actions" not in result:
            return Refusal("inference failed (policy returned no 'actions')")
        reply = dict(result)
        reply["server_timing"] = {"infer_ms": timing.infer_ms, "queue_ms": timing.queue_ms,
                                  "decode_ms": decode_ms, "batch_size": timing.batch_size}
        if prompt_ms:
            reply["server_timing"]["prompt_ms"] = prompt_ms
        if session.prev_total_ms is not None:
            reply["server_timing"]["prev_total_ms"] = session.prev_total_ms
        try:
            frame = packb(reply)
        except CodecError as exc:
            logger.error("client %d: result not encodable: %s", session.client_id, exc)
            return Refusal("inference failed (result could not be encoded)")
        session.requests += 1
        return frame, t0

    def _control(self, msg: dict, session: ClientSession) -> tuple[bytes, None] | Refusal:
        cmd = msg[CTRL_KEY]
        if not isinstance(cmd, str):
            return Refusal(f"bad control frame: {CTRL_KEY!r} = {_describe(cmd)}; expected "
                           f"one of the strings {list(CTRL_COMMANDS)}")
        if cmd not in CTRL_COMMANDS:
            return Refusal(f"unknown control command {cmd[:40]!r}; allowed: "
                           f"{list(CTRL_COMMANDS)}")
        for key, value in msg.items():
            if key != CTRL_KEY and not isinstance(value, (str, int, float, bool)):
                return Refusal(f"bad control frame: key {str(key)[:40]!r} = {_describe(value)}; "
                               f"control frame values must be str, int, float or bool")
        session.requests = 0
        session.prev_total_ms = None
        session.episode = {str(k): v for k, v in msg.items() if k != CTRL_KEY}
        return packb({"__ack__": cmd}), None


def _describe(value: Any) -> str:
    """A short description of a decoded value for an error (never its whole content)."""
    if hasattr(value, "dtype") and hasattr(value, "shape"):
        return f"a {value.dtype.str!r} array of shape {list(value.shape)}"
    return f"a {type(value).__name__}"


class ServerThread:
    """Run a :class:`PolicyServer` on its own event loop in a background thread.

    Used by tests, benchmarks and embedding; ``hermite-vla serve`` runs the loop in the main
    thread instead. Use as a context manager, or call :meth:`start` / :meth:`stop`.
    """

    def __init__(self, policy: Policy, config: ServerConfig | None = None,
                 api_key: str | None = None, reserved_key: str | None = None) -> None:
        self.server = PolicyServer(policy, config, api_key, reserved_key)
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

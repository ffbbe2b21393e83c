"""Policy server and client configuration (section ``server`` of config/*.yaml).

Example (ROS params-file layout)::

    server:
      host: 127.0.0.1
      port: 8000
      max_frame_bytes: 8388608
      max_batch: 1            # 1 = no micro-batching
      idle_timeout_s: 30.0    # a client with no inference for this long is closed
      evict_idle_after_s: 10.0  # a client idle this long gives its slot to a newcomer
      reserved_key_env: HERMITE_VLA_ROBOT_KEY  # the robot's key: a slot no one can evict
      max_prompt_chars: 2048  # longer prompts are refused (the connection stays open)
      prompt_cache_entries: 1000     # in-memory LRU of prompt embeddings ...
      prompt_cache_bytes: 10000000   # ... and its size bound, bytes
      persist_prompts: ["pick up the cube"]  # embeddings written to disk (besides the
                                             # checkpoint's own instructions)
      tls_cert_file: ""       # PEM chain + key: serve wss:// (needed off loopback)
      tls_key_file: ""
      client:
        url: ws://127.0.0.1:8000   # wss://host:port for a TLS server
        ca_file: ""                # CA that signed the server's certificate ("" = system)
        request_timeout_s: 2.0
        key_map: ["images/scene=observation/image", "state=observation/state"]

The API key is never stored in a config file: the server and the client read it from the
environment variable named by ``api_key_env`` (authentication is on when it is set); the
robot's reserved-slot key likewise from ``reserved_key_env``. See ``docs/serving.md``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from policy_server.models.text_cache import largest_entry_bytes
from vla_contracts.param_schema import ParamError, check_params, param

_SECONDS = "> 0 s and finite"


@dataclass(frozen=True)
class ClientConfig:
    """Websocket client (``policy_node``'s ``remote`` backend).

    Attributes:
        url: server address, ``ws://host:port`` or ``wss://host:port`` for a TLS server
            (``host:port`` is accepted too and means ``ws://``).
        ca_file: for ``wss://``: PEM file of the CA that signed the server's certificate;
            the certificate and its host name are verified against it ("" = the system
            trust store). Must stay "" for ``ws://`` URLs.
        api_key_env: environment variable holding the API key sent as
            ``Authorization: Api-Key <key>`` (unset or empty: no header).
        connect_timeout_s: limit for one TCP + websocket handshake + metadata frame, seconds.
        connect_retries: further connection attempts after the first fails (bounded).
        backoff_s: wait before the first retry, seconds; doubles per retry.
        backoff_max_s: cap on the wait between retries, seconds.
        request_timeout_s: limit for one request's round trip, seconds; on expiry the
            connection is dropped and :class:`RequestTimeoutError` raised.
        key_map: ``"ours=theirs"`` entries renaming observation keys (slash paths such as
            ``images/scene``) before sending, so the client can talk to an openpi server
            that expects e.g. ``observation/image``. Unmapped keys keep their nested place.
        action_key: reply key holding the T x D chunk (openpi servers use ``actions``).
    """

    url: str = "ws://127.0.0.1:8000"
    ca_file: str = ""
    api_key_env: str = "HERMITE_VLA_API_KEY"
    connect_timeout_s: float = param(5.0, gt=0, allowed=_SECONDS)
    connect_retries: int = param(5, ge=0)
    backoff_s: float = param(0.1, ge=0)
    backoff_max_s: float = param(2.0, ge=0)
    request_timeout_s: float = param(5.0, gt=0, allowed=_SECONDS)
    key_map: tuple[str, ...] = ()
    action_key: str = "actions"

    def __post_init__(self) -> None:
        check_params(self, "client")
        if not self.backoff_s <= self.backoff_max_s:
            raise ParamError(f"client.backoff_s must be in [0, backoff_max_s="
                             f"{self.backoff_max_s}] s, got {self.backoff_s}")
        for entry in self.key_map:
            ours, sep, theirs = entry.partition("=")
            if not sep or not ours.strip() or not theirs.strip():
                raise ParamError(f"client.key_map entry {entry!r} must look like "
                                 f"'images/scene=observation/image'")


@dataclass(frozen=True)
class ServerConfig:
    """Websocket policy server (``hermite-vla serve``).

    Attributes:
        host: bind address; 127.0.0.1 (loopback only) unless told otherwise.
        port: TCP port (0 picks a free one).
        api_key_env: environment variable holding the API key the server requires
            (unset or empty: no authentication).
        max_frame_bytes: largest accepted websocket message, bytes; larger ones are refused
            (close 1009) before being buffered.
        max_clients: simultaneous connections besides the reserved ones; a newcomer beyond it
            takes the slot of the client idle longest, if that one has been idle for more
            than ``evict_idle_after_s``, else gets HTTP 503 at the handshake. A slot is held
            only while its client is active or idle for less than ``idle_timeout_s``.
        max_batch: micro-batching: up to this many concurrent requests share one forward
            pass (1 = off).
        max_wait_ms: micro-batching: how long the first request of a batch waits for others,
            milliseconds.
        inference_threads: worker threads running inference (off the event loop); more
            than 1 only for a policy whose ``infer`` is thread-safe (``LocalPolicy`` shares
            one noise generator, so keep 1 and use micro-batching for concurrency).
        allow_extra_keys: accept observation keys the policy's observation_spec lacks.
        reject_nonfinite: refuse float observation arrays holding NaN/inf.
        idle_timeout_s: a connection that completes no inference for this long, seconds
            (counted from the handshake and from each inference reply; not while its
            inference runs; control frames and pings do not count as activity), is
            closed with code 1000 and a reason naming this setting, freeing its slot. Also
            bounds a client that trickles a frame byte by byte. Clients reconnect on their
            next request.
        evict_idle_after_s: a connection with no inference for more than this long,
            seconds, is closed (code 1000, a reason naming this setting) when a new client
            needs its slot. Control frames (``__ctrl__`` messages, websocket pings) are not
            activity. Connections holding the reserved key are never evicted.
        reserved_key_env: environment variable holding the robot's key (unset or empty:
            none). A client presenting it (``Authorization: Api-Key <key>``, in place of the
            API key) gets one of ``reserved_slots`` slots kept apart from ``max_clients`` and
            is never evicted for a newcomer; it must differ from the API key.
        reserved_slots: slots only the reserved key may use (>= 1; a robot key holder
            beyond them competes for the ``max_clients`` slots, still never evicted).
        max_prompt_chars: longest accepted text value (the prompt), characters; a longer one
            is refused with a text reply naming the limit and the length, and the connection
            stays open for the next request.
        prompt_cache_entries: most prompt embeddings kept in memory for client prompts (a
            least-recently-used cache; :mod:`policy_server.models.text_cache`).
        prompt_cache_bytes: most bytes those entries may hold (prompt text + embedding); at
            least one entry of a ``max_prompt_chars`` prompt (about 4 bytes a character plus
            1,536), so a prompt embedded ahead of inference is still cached when it runs.
        persist_prompts: prompts the operator names: embedded at start-up, kept in memory
            for good and written to the user's prompt cache file. Besides these only the
            checkpoint's own instructions are ever read from disk; client prompts stay in
            memory.
        handshake_timeout_s: limit from TCP accept to an open websocket (TLS and HTTP
            upgrade included), seconds; silent connections are dropped after it.
        send_timeout_s: limit for writing one frame to a client, seconds; a client that
            does not read its replies is dropped after it (no close handshake).
        tls_cert_file: PEM certificate chain of the server; with ``tls_key_file`` the
            server speaks ``wss://`` only ("" = plain ``ws://``, fine on loopback).
        tls_key_file: PEM private key matching ``tls_cert_file``.
        client: the matching client settings.
    """

    host: str = "127.0.0.1"
    port: int = param(8000, ge=0, le=65535)
    api_key_env: str = "HERMITE_VLA_API_KEY"
    max_frame_bytes: int = param(8 * 1024 * 1024, ge=1024)
    max_clients: int = param(8, ge=1)
    max_batch: int = param(1, ge=1)
    max_wait_ms: float = param(2.0, ge=0, le=1000)
    inference_threads: int = param(1, ge=1)
    allow_extra_keys: bool = False
    reject_nonfinite: bool = True
    idle_timeout_s: float = param(30.0, gt=0, allowed=_SECONDS)
    evict_idle_after_s: float = param(10.0, gt=0, allowed=_SECONDS)
    reserved_key_env: str = "HERMITE_VLA_ROBOT_KEY"
    reserved_slots: int = param(1, ge=1)
    max_prompt_chars: int = param(2048, ge=1)
    prompt_cache_entries: int = param(1000, ge=1)
    prompt_cache_bytes: int = param(10_000_000, ge=4096)
    persist_prompts: tuple[str, ...] = ()
    handshake_timeout_s: float = param(10.0, gt=0, allowed=_SECONDS)
    send_timeout_s: float = param(5.0, gt=0, allowed=_SECONDS)
    tls_cert_file: str = ""
    tls_key_file: str = ""
    client: ClientConfig = field(default_factory=ClientConfig)

    def __post_init__(self) -> None:
        check_params(self, "server")
        floor = largest_entry_bytes(self.max_prompt_chars)
        if self.prompt_cache_bytes < floor:
            raise ParamError(f"server.prompt_cache_bytes must be >= {floor} bytes (one cached "
                             f"prompt of max_prompt_chars={self.max_prompt_chars} characters "
                             f"with its embedding), got {self.prompt_cache_bytes}")
        for i, prompt in enumerate(self.persist_prompts):
            if not isinstance(prompt, str) or not prompt or len(prompt) > self.max_prompt_chars:
                raise ParamError(f"server.persist_prompts[{i}] must be a non-empty string of "
                                 f"at most max_prompt_chars={self.max_prompt_chars} "
                                 f"characters, got {str(prompt)[:40]!r}")
        if bool(self.tls_cert_file) != bool(self.tls_key_file):
            given = "tls_cert_file" if self.tls_cert_file else "tls_key_file"
            raise ParamError(f"server.tls_cert_file and server.tls_key_file (serve --tls-cert "
                             f"/ --tls-key) must be set together; only {given} is set")

    @property
    def tls(self) -> bool:
        """True when the server speaks ``wss://`` (certificate and key configured)."""
        return bool(self.tls_cert_file)

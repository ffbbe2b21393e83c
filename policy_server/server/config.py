"""Policy server and client configuration (section ``server`` of config/*.yaml).

Example (ROS params-file layout)::

    server:
      host: 127.0.0.1
      port: 8000
      max_frame_bytes: 8388608
      max_batch: 1            # 1 = no micro-batching
      client:
        url: ws://127.0.0.1:8000
        request_timeout_s: 2.0
        key_map: ["images/scene=observation/image", "state=observation/state"]

The API key is never stored in a config file: the server and the client read it from the
environment variable named by ``api_key_env`` (authentication is on when it is set).
"""
from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class ClientConfig:
    """Websocket client (``policy_node``'s ``remote`` backend).

    Attributes:
        url: server address, ``ws://host:port`` (``host:port`` is accepted too).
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
    api_key_env: str = "HERMITE_VLA_API_KEY"
    connect_timeout_s: float = 5.0
    connect_retries: int = 5
    backoff_s: float = 0.1
    backoff_max_s: float = 2.0
    request_timeout_s: float = 5.0
    key_map: tuple[str, ...] = ()
    action_key: str = "actions"

    def __post_init__(self) -> None:
        for name in ("connect_timeout_s", "request_timeout_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"client.{name} must be > 0 s, got {getattr(self, name)}")
        if self.connect_retries < 0:
            raise ValueError(f"client.connect_retries must be >= 0, got {self.connect_retries}")
        if not 0 <= self.backoff_s <= self.backoff_max_s:
            raise ValueError(f"client.backoff_s must be in [0, backoff_max_s="
                             f"{self.backoff_max_s}] s, got {self.backoff_s}")
        for entry in self.key_map:
            ours, sep, theirs = entry.partition("=")
            if not sep or not ours.strip() or not theirs.strip():
                raise ValueError(f"client.key_map entry {entry!r} must look like "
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
        max_clients: simultaneous connections; more get HTTP 503 at the handshake.
        max_batch: micro-batching: up to this many concurrent requests share one forward
            pass (1 = off).
        max_wait_ms: micro-batching: how long the first request of a batch waits for others,
            milliseconds.
        inference_threads: worker threads running inference (off the event loop); more
            than 1 only for a policy whose ``infer`` is thread-safe (``LocalPolicy`` shares
            one noise generator, so keep 1 and use micro-batching for concurrency).
        allow_extra_keys: accept observation keys the policy's observation_spec lacks.
        reject_nonfinite: refuse float observation arrays holding NaN/inf.
        client: the matching client settings.
    """

    host: str = "127.0.0.1"
    port: int = 8000
    api_key_env: str = "HERMITE_VLA_API_KEY"
    max_frame_bytes: int = 8 * 1024 * 1024
    max_clients: int = 8
    max_batch: int = 1
    max_wait_ms: float = 2.0
    inference_threads: int = 1
    allow_extra_keys: bool = False
    reject_nonfinite: bool = True
    client: ClientConfig = field(default_factory=ClientConfig)

    def __post_init__(self) -> None:
        if not 0 <= self.port <= 65535:
            raise ValueError(f"server.port must be in [0, 65535], got {self.port}")
        if self.max_frame_bytes < 1024:
            raise ValueError(f"server.max_frame_bytes must be >= 1024 bytes, got "
                             f"{self.max_frame_bytes}")
        for name in ("max_clients", "max_batch", "inference_threads"):
            if getattr(self, name) < 1:
                raise ValueError(f"server.{name} must be >= 1, got {getattr(self, name)}")
        if not 0 <= self.max_wait_ms <= 1000:
            raise ValueError(f"server.max_wait_ms must be in [0, 1000] ms, got "
                             f"{self.max_wait_ms}")

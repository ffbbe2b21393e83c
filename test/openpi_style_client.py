"""A minimal openpi-style client (and server), written from openpi's wire protocol.

This deliberately does NOT use ``policy_server.server`` code: it re-implements what
``openpi_client.msgpack_numpy`` and ``openpi_client.websocket_client_policy`` do, so a test
that passes against our server shows wire compatibility with openpi's own client (which
cannot be installed here: ``openpi-client`` pins numpy<2).

Protocol as openpi implements it:
- arrays: ``{b"__ndarray__": True, b"data": arr.tobytes(), b"dtype": arr.dtype.str,
  b"shape": arr.shape}``; numpy scalars: ``{b"__npgeneric__": True, b"data": x.item(),
  b"dtype": x.dtype.str}``; object/void/complex dtypes refused; packed with
  ``msgpack.Packer(default=...)`` and read with ``msgpack.unpackb(object_hook=...)``;
- connect with ``websockets.sync.client.connect(uri, compression=None, max_size=None,
  additional_headers={"Authorization": f"Api-Key {key}"} if key)``; the first frame from the
  server is the metadata; each ``infer`` sends one packed observation and reads one reply; a
  text reply is an error.

``OpenpiStyleServer`` is the matching minimal server (as openpi's
``serving/websocket_policy_server.py``: metadata first, ``server_timing`` with ``infer_ms``
and ``prev_total_ms``, no observation spec, no control frames), used to check that our
client also talks to a plain openpi server.
"""
from __future__ import annotations

import asyncio
import functools
import http
import threading
import time
from typing import Any, Callable

import msgpack
import numpy as np
import websockets.asyncio.server
import websockets.sync.client


def pack_array(obj: Any) -> Any:
    if isinstance(obj, (np.ndarray, np.generic)) and obj.dtype.kind in ("V", "O", "c"):
        raise ValueError(f"Unsupported dtype: {obj.dtype}")
    if isinstance(obj, np.ndarray):
        return {b"__ndarray__": True, b"data": obj.tobytes(), b"dtype": obj.dtype.str,
                b"shape": obj.shape}
    if isinstance(obj, np.generic):
        return {b"__npgeneric__": True, b"data": obj.item(), b"dtype": obj.dtype.str}
    return obj


def unpack_array(obj: dict) -> Any:
    if b"__ndarray__" in obj:
        return np.ndarray(buffer=obj[b"data"], dtype=np.dtype(obj[b"dtype"]),
                          shape=obj[b"shape"])
    if b"__npgeneric__" in obj:
        return np.dtype(obj[b"dtype"]).type(obj[b"data"])
    return obj


Packer = functools.partial(msgpack.Packer, default=pack_array)
packb = functools.partial(msgpack.packb, default=pack_array)
unpackb = functools.partial(msgpack.unpackb, object_hook=unpack_array)


class OpenpiStyleClient:
    """openpi's ``WebsocketClientPolicy`` reduced to its wire behaviour (one attempt)."""

    def __init__(self, uri: str, api_key: str | None = None) -> None:
        headers = {"Authorization": f"Api-Key {api_key}"} if api_key else None
        self._packer = Packer()
        self.ws = websockets.sync.client.connect(uri, compression=None, max_size=None,
                                                 additional_headers=headers, open_timeout=5,
                                                 legacy=True)  # direct connection object
        self.metadata = unpackb(self.ws.recv(timeout=5))

    def send_raw(self, data: bytes | str) -> Any:
        """Send any frame; return the decoded reply, or the text of a text reply."""
        self.ws.send(data)
        reply = self.ws.recv(timeout=10)
        return reply if isinstance(reply, str) else unpackb(reply)

    def infer(self, obs: dict) -> dict:
        reply = self.send_raw(self._packer.pack(obs))
        if isinstance(reply, str):
            raise RuntimeError(f"Error in inference server:\n{reply}")
        return reply

    def close(self) -> None:
        self.ws.close()


class OpenpiStyleServer:
    """openpi's serving loop reduced to its wire behaviour, on a background thread.

    Args:
        infer: observation -> action dict (runs inline in the handler, as openpi does).
        metadata: sent on connect.
    """

    def __init__(self, infer: Callable[[dict], dict], metadata: dict | None = None) -> None:
        self._infer, self._metadata = infer, metadata or {}
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Event | None = None
        self._ready = threading.Event()
        self._thread = threading.Thread(target=lambda: asyncio.run(self._main()), daemon=True)
        self.port = 0
        self.requests: list[dict] = []

    async def _handler(self, ws: websockets.asyncio.server.ServerConnection) -> None:
        packer = Packer()
        await ws.send(packer.pack(self._metadata))
        prev_total = None
        while True:
            try:
                start = time.monotonic()
                obs = unpackb(await ws.recv())
                self.requests.append(obs)
                t = time.monotonic()
                action = self._infer(obs)
                action["server_timing"] = {"infer_ms": (time.monotonic() - t) * 1000}
                if prev_total is not None:
                    action["server_timing"]["prev_total_ms"] = prev_total * 1000
                await ws.send(packer.pack(action))
                prev_total = time.monotonic() - start
            except websockets.ConnectionClosed:
                break

    @staticmethod
    def _health(conn, request):
        if request.path == "/healthz":
            return conn.respond(http.HTTPStatus.OK, "OK\n")
        return None

    async def _main(self) -> None:
        self._loop, self._stop = asyncio.get_running_loop(), asyncio.Event()
        async with websockets.asyncio.server.serve(
                self._handler, "127.0.0.1", 0, compression=None, max_size=None,
                process_request=self._health) as server:
            self.port = server.sockets[0].getsockname()[1]
            self._ready.set()
            await self._stop.wait()

    def __enter__(self) -> OpenpiStyleServer:
        self._thread.start()
        assert self._ready.wait(10), "openpi-style server did not start"
        return self

    def __exit__(self, *exc: object) -> None:
        assert self._loop is not None and self._stop is not None
        self._loop.call_soon_threadsafe(self._stop.set)
        self._thread.join(10)

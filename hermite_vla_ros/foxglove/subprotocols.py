"""Serve clients that speak the Foxglove WebSocket protocol under its older name.

foxglove-sdk servers accept only the subprotocol ``foxglove.sdk.v1`` (and ``foxglove.sdk.v1.1``);
Foxglove's ``@foxglove/ws-protocol`` client, Lichtblick and older Foxglove offer
``foxglove.websocket.v1`` and get HTTP 400. The two names are the same protocol (ws-protocol's
``docs/spec.md``; Foxglove renamed it when the bridge moved to the SDK), so
:class:`SubprotocolFront` listens on the public port in front of the SDK server (on a private
loopback port) and, for a client that offers only the old name, rewrites the one handshake
header on the way in (``foxglove.websocket.v1`` -> ``foxglove.sdk.v1``) and the answer's on the
way out; every byte after the handshake is passed through untouched, both ways. A client that
offers the new name is passed through unchanged.
"""
from __future__ import annotations

import asyncio
import re
import threading

OLD = "foxglove.websocket.v1"
"""The protocol's name in ws-protocol, Lichtblick and Foxglove before the SDK."""
SDK_NAMES = ("foxglove.sdk.v1", "foxglove.sdk.v1.1")
"""Names foxglove-sdk's handshake accepts."""
MAX_HEADER_BYTES = 64 * 1024
"""A handshake longer than this is refused (the connection is closed)."""
_PROTOCOL_LINE = re.compile(rb"^sec-websocket-protocol:([^\r\n]*)", re.IGNORECASE | re.MULTILINE)


def offered(request: bytes) -> list[str]:
    """The subprotocols a handshake request offers (every ``Sec-WebSocket-Protocol`` line)."""
    return [name.strip() for m in _PROTOCOL_LINE.finditer(request)
            for name in m.group(1).decode("latin-1").strip().split(",") if name.strip()]


def rewrite_request(request: bytes) -> tuple[bytes, bool]:
    """``(request, renamed)``: a request offering :data:`OLD` and none of :data:`SDK_NAMES`
    gets one ``Sec-WebSocket-Protocol: foxglove.sdk.v1`` line instead of its own; any other
    request is returned as it is."""
    names = offered(request)
    if OLD not in names or any(n in SDK_NAMES for n in names):
        return request, False
    head, sep, rest = request.partition(b"\r\n")
    lines = [ln for ln in rest.split(b"\r\n") if not _PROTOCOL_LINE.match(ln)]
    lines.insert(0, b"Sec-WebSocket-Protocol: " + SDK_NAMES[0].encode())
    return head + sep + b"\r\n".join(lines), True


def rewrite_response(response: bytes) -> bytes:
    """The SDK's handshake answer with its chosen subprotocol named :data:`OLD` again (a
    client must get back a name it offered)."""
    return _PROTOCOL_LINE.sub(b"Sec-WebSocket-Protocol: " + OLD.encode(), response, count=1)


async def _read_head(reader: asyncio.StreamReader) -> bytes:
    """An HTTP head up to and including the blank line."""
    return await reader.readuntil(b"\r\n\r\n")


async def _pump(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
    try:
        while data := await reader.read(65536):
            writer.write(data)
            await writer.drain()
    except (ConnectionError, asyncio.CancelledError):
        pass
    finally:
        writer.close()


class SubprotocolFront:
    """A TCP front on ``host:port`` for the server at ``127.0.0.1:upstream_port`` (module
    docstring); runs its own asyncio loop in a daemon thread.

    Args:
        upstream_port: the foxglove-sdk server's port (on 127.0.0.1).
        host: interface to bind.
        port: TCP port (0 = any free port; :attr:`port` tells which).
    """

    def __init__(self, upstream_port: int, host: str = "127.0.0.1", port: int = 0) -> None:
        self.upstream_port = upstream_port
        self.renamed = 0
        """Connections whose handshake was renamed (old-name clients served)."""
        self._loop = asyncio.new_event_loop()
        self._server = self._loop.run_until_complete(
            asyncio.start_server(self._serve, host, port, limit=MAX_HEADER_BYTES))
        self.port = int(self._server.sockets[0].getsockname()[1])
        self._thread = threading.Thread(target=self._loop.run_forever,
                                        name="foxglove_subprotocol_front", daemon=True)
        self._thread.start()

    async def _serve(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        try:
            request, renamed = rewrite_request(await _read_head(reader))
            up_reader, up_writer = await asyncio.open_connection(
                "127.0.0.1", self.upstream_port, limit=MAX_HEADER_BYTES)
        except (asyncio.IncompleteReadError, asyncio.LimitOverrunError, ConnectionError):
            writer.close()
            return
        up_writer.write(request)
        await up_writer.drain()
        try:
            response = await _read_head(up_reader)
        except (asyncio.IncompleteReadError, asyncio.LimitOverrunError, ConnectionError):
            writer.close()
            up_writer.close()
            return
        if renamed and response.startswith(b"HTTP/1.1 101"):
            response = rewrite_response(response)
            self.renamed += 1
        writer.write(response)
        await writer.drain()
        await asyncio.gather(_pump(reader, up_writer), _pump(up_reader, writer))

    async def _stop(self) -> None:
        self._server.close()
        tasks = [t for t in asyncio.all_tasks() if t is not asyncio.current_task()]
        for task in tasks:
            task.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)

    def close(self) -> None:
        """Stop listening and drop open connections; ends the loop and its thread."""
        if self._loop.is_closed():
            return
        try:
            asyncio.run_coroutine_threadsafe(self._stop(), self._loop).result(5.0)
        finally:
            self._loop.call_soon_threadsafe(self._loop.stop)
            self._thread.join(5.0)
            if not self._thread.is_alive():
                self._loop.close()
